"""Greedy-safe heuristic (paper Algorithm 2).

``q = ShieldDiscretizer(o)``; in a nominal discrete state pick the mode with the best one-step
reward (science), otherwise the shield's strategy action. The discretizer reads the
observation itself (through the inverse of the task's declared observation model,
``Task.obs_summary``), so the heuristic is an ordinary
:class:`~opsrl.agents.policy.Policy` usable wherever PPO is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opsrl.shields.synthesis import Shield


class HeuristicPolicy:
    """Algorithm 2 over a shield and an observation -> summary map."""

    def __init__(
        self, shield: Shield, obs_summary: Callable[[Any], dict[str, Any]], name: str = "heuristic"
    ) -> None:
        self.name = name
        self.shield = shield
        self.obs_summary = obs_summary
        self._nominal = np.zeros(shield.abstraction.n_states, dtype=bool)
        self._nominal[list(shield.nominal_states)] = True

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """Algorithm 2 for a batch: the reward mode in nominal states, else the shield's strategy.

        Args:
            obs: observations (N, dim); classified through ``obs_summary`` and the shield's
                abstraction.
            step: decisions taken so far (N,), unused.

        Returns:
            Modes (N,) int64.
        """
        q = self.shield.classify(self.obs_summary(obs))
        fallback = np.where(
            self.shield.strategy[q] >= 0, self.shield.strategy[q], self.shield.reward_mode
        )
        return np.where(self._nominal[q], self.shield.reward_mode, fallback).astype(np.int64)


def heuristic_policy(
    task: str, obs_model: str = "ldr", params: Any = None, lam: float = 1.0
) -> HeuristicPolicy:
    """The greedy-safe heuristic of a task with its default shield."""
    from opsrl.envs.shielding import default_shield
    from opsrl.tasks.base import get_task

    t = get_task(task)
    t.check_obs_model(obs_model)
    p = params if params is not None else t.params_type.nominal()
    return HeuristicPolicy(default_shield(task, lam), lambda o: t.obs_summary(o, obs_model, p))
