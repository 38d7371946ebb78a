"""Runtime shields: the post-posed shield of paper Fig. 2, for training and evaluation alike.

The shield lives in :class:`opsrl.envs.core.BatchCore`, so every adapter (Gymnasium single and
vector environments, the stable-baselines3 VecEnv, Basilisk subprocess environments) applies
it the same way before the backend steps: the agent proposes a mode, the shield classifies
the current state summary and replaces a disallowed mode by its strategy's. ``info`` carries
``shield_intervened`` per step; episodes report their intervention count.

``gymnasium.make(id, shield=True)`` applies the task's default shield; the wrappers below do
the same for environments already built.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
from stable_baselines3.common.vec_env.base_vec_env import VecEnvWrapper

from opsrl.shields.synthesis import SafetyModel, Shield, synthesize


def safety_model(task: str) -> SafetyModel:
    """The task's declared safety model (its ``Task.safety_model_factory``)."""
    from opsrl.tasks.base import get_task

    model: SafetyModel = get_task(task).safety_model()
    return model


@functools.lru_cache(maxsize=32)
def default_shield(task: str, lam: float = 1.0) -> Shield:
    """The task's default shield: its expert safety MDP solved for ``G !fail``, lambda-shield."""
    shield, _, _ = synthesize(safety_model(task), lam)
    return shield


def _core_of(env: Any) -> Any:
    core = getattr(getattr(env, "unwrapped", env), "core", None)
    if core is None:
        raise TypeError(f"{type(env).__name__} is not an opsrl environment (no .core)")
    return core


class ShieldWrapper(gymnasium.Wrapper):
    """Installs a shield (default: the task's) into an opsrl Gymnasium environment."""

    def __init__(self, env: gymnasium.Env, shield: Shield | None = None) -> None:
        super().__init__(env)
        core = _core_of(env)
        core.shield = shield or default_shield(core.task.name)
        self.shield = core.shield
        self.interventions = 0

    def reset(self, **kwargs: Any) -> Any:
        """Reset the environment and the episode's intervention count."""
        self.interventions = 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        """Step the environment; ``info['episode_interventions']`` counts this episode's."""
        obs, r, term, trunc, info = self.env.step(action)
        self.interventions += int(bool(info.get("shield_intervened", False)))
        info["episode_interventions"] = self.interventions
        return obs, r, term, trunc, info


class ShieldVecEnv(VecEnvWrapper):
    """Installs a shield into an :class:`~opsrl.envs.vector.OpsSB3VecEnv`."""

    def __init__(self, venv: Any, shield: Shield | None = None) -> None:
        super().__init__(venv)
        core = _core_of(venv)
        core.shield = shield or default_shield(core.task.name)
        self.shield = core.shield

    def reset(self) -> Any:
        """Reset the shielded vector environment (the shield lives in its core)."""
        return self.venv.reset()

    def step_wait(self) -> Any:
        """Step the shielded vector environment (the core applies the shield)."""
        return self.venv.step_wait()
