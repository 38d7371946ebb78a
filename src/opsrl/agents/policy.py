"""The Policy protocol every agent implements, and the simple baseline policies.

A policy maps a batch of observations (N, dim) and the decision index of each episode (N,)
to modes (N,). Studies and evaluation never special-case an agent type.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from opsrl.tasks import DEFAULT_TASK


@runtime_checkable
class Policy(Protocol):
    """act(obs (N, dim), step (N,)) -> modes (N,) int."""

    name: str

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """The modes of a batch of N spacecraft.

        Args:
            obs: observations (N, dim), the task's observation model.
            step: decisions taken so far in each episode (N,).

        Returns:
            Modes (N,) int64.
        """


class RandomPolicy:
    """Uniformly random modes (seeded)."""

    def __init__(self, n_modes: int, seed: int = 0) -> None:
        self.name = "random"
        self.n_modes = n_modes
        self.rng = np.random.default_rng(seed)

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """Modes drawn uniformly from ``[0, n_modes)`` with the policy's generator."""
        return self.rng.integers(self.n_modes, size=len(obs))


class ConstantPolicy:
    """Always the same mode (e.g. ``always-science``: mode 0)."""

    def __init__(self, mode: int, name: str) -> None:
        self.name = name
        self.mode = mode

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """``mode`` for every spacecraft."""
        return np.full(len(obs), self.mode, dtype=np.int64)


class SB3Policy:
    """A trained stable-baselines3 model as a Policy (deterministic by default)."""

    def __init__(self, model: Any, name: str = "ppo", deterministic: bool = True) -> None:
        self.name = name
        self.model = model
        self.deterministic = deterministic

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """The model's action for each observation (deterministic unless configured otherwise)."""
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return np.asarray(action, dtype=np.int64).reshape(-1)


BASELINES = ("random", "always-science", "heuristic")


def baseline_policy(
    name: str, n_modes: int, seed: int = 0, task: str = DEFAULT_TASK, obs_model: str = "ldr"
) -> Policy:
    """A named baseline: ``random``, ``always-science`` or ``heuristic`` (Algorithm 2)."""
    if name == "heuristic":
        from opsrl.agents.heuristic import heuristic_policy

        return heuristic_policy(task, obs_model)
    if name == "random":
        return RandomPolicy(n_modes, seed)
    if name == "always-science":
        return ConstantPolicy(0, "always-science")
    raise ValueError(f"policy={name!r}: baselines are {BASELINES}")
