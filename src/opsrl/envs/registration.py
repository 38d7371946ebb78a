"""Gymnasium ids of the registered opsrl tasks (design.md, Environments).

Each task declares its ids (``Task.env_ids``); :func:`register_all` registers those of every
task in the registry (built-ins, ``opsrl.tasks`` entry points, :func:`register_task`) and is
idempotent: call it again after registering a task at run time.
"""

from __future__ import annotations

import gymnasium

from opsrl.tasks.base import loaded_tasks


def register_all() -> None:
    """Register the Gymnasium id of every task's ``env_ids`` not registered yet."""
    for task in loaded_tasks():
        for env_id in task.env_ids:
            if env_id.id in gymnasium.registry:
                continue
            kwargs: dict[str, object] = {"task": task.name}
            if env_id.backend is not None:
                kwargs["backend"] = env_id.backend
            gymnasium.register(
                id=env_id.id,
                entry_point="opsrl.envs.env:OpsEnv",
                vector_entry_point="opsrl.envs.vector:OpsVectorEnv" if env_id.vector else None,
                kwargs=kwargs,
            )
