"""Transition counts of a task's safety abstraction, estimated by simulation.

The integration layer of the shields: it steps a task's batched backend
(:class:`opsrl.envs.core.BatchCore`), so it lives apart from the pure shield core
(:mod:`opsrl.shields.synthesis` turns the counts into a safety MDP, paper Eq. 8).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from opsrl.envs.core import BatchCore
from opsrl.shields.synthesis import SafetyModel

__all__ = ["estimate_counts"]


def estimate_counts(
    task: Any,
    model: SafetyModel,
    n_envs: int = 256,
    n_steps: int = 200,
    seed: int = 0,
    params: Any = None,
    backend: str | None = None,
    shield: Any = None,
) -> dict[tuple[int, int, int], int]:
    """(state, mode, next state) counts from random-mode rollouts of the batched backend.

    ``n_envs`` spacecraft from random ICs (seeds ``seed + i``) take uniformly random modes for
    ``n_steps`` decisions each (auto-reset after an episode ends); every decision from a
    non-fail discrete state counts once, a terminated step as a move to ``fail``. Behind a
    ``shield`` the random modes are filtered by it and the executed modes are counted.
    """
    core = BatchCore(task, n_envs, params=params, backend=backend, autoreset=True, shield=shield)
    core.seed([seed + i for i in range(n_envs)])
    core.reset()
    rng = np.random.default_rng(seed)
    counter: Counter[tuple[int, int, int]] = Counter()
    ab = model.abstraction
    for _ in range(n_steps):
        s0 = ab.classify(core.summary())
        modes = rng.integers(core.task.n_modes, size=n_envs)
        out = core.step(modes)
        if shield is not None:
            modes = np.asarray(out.info["mode"], dtype=np.int64)
        # the summary of the state each spacecraft reached (before any auto-reset)
        s1 = ab.classify(out.info)
        s1 = np.where(out.terminated, ab.fail_state, s1)
        live = s0 != ab.fail_state
        counter.update(zip(s0[live].tolist(), modes[live].tolist(), s1[live].tolist(), strict=True))
    return dict(counter)
