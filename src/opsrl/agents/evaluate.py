"""Batched evaluation of any Policy: one episode per spacecraft, all stepped together."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from opsrl.agents.policy import Policy
from opsrl.envs.core import BatchCore
from opsrl.tasks.base import ConfigError, get_task

MAX_EPISODES = 1_000_000
"""Largest evaluation accepted: about half an hour of stationkeeping on 2 shared cores (10,000
random-policy episodes, 995,000 decisions, took 19 s) and hours on the LEO surrogate."""
BATCH_EPISODES = 10_000
"""Episodes stepped together: bounds memory (a batch's state) for large evaluations."""


@dataclass(frozen=True)
class EvalResult:
    """Per-episode returns and failures of an evaluation (plain data, JSON-ready)."""

    policy: str
    task: str
    ic: str
    returns: list[float]
    failures: list[str]  # "" for episodes that did not fail
    lengths: list[int]

    @property
    def mean(self) -> float:
        """Mean episode return."""
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Standard deviation of the episode returns (population, ``ddof=0``)."""
        return float(np.std(self.returns))

    @property
    def failure_rate(self) -> float:
        """Fraction of episodes that ended in a failure."""
        return float(np.mean([f != "" for f in self.failures]))

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready): the per-episode lists plus mean, std and failure rate."""
        return {
            "policy": self.policy,
            "task": self.task,
            "ic": self.ic,
            "mean": self.mean,
            "std": self.std,
            "failure_rate": self.failure_rate,
            "returns": self.returns,
            "failures": self.failures,
            "lengths": self.lengths,
        }


def evaluate(
    policy: Policy,
    task: str,
    episodes: int = 100,
    ic: str = "random",
    obs_model: str = "ldr",
    seed: int = 0,
    backend: str | None = None,
    task_params: dict[str, Any] | None = None,
    shield: Any = None,
) -> EvalResult:
    """Run ``episodes`` episodes (spacecraft i seeded ``seed + i``) and collect returns.

    Batched backends step up to :data:`BATCH_EPISODES` episodes together; backends holding one
    simulation per process (Basilisk) run them one after another in this process. More than
    :data:`MAX_EPISODES` episodes raise :class:`ConfigError`.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError("episodes", episodes, "must be an integer >= 1")
    if episodes > MAX_EPISODES:
        raise ConfigError(
            "episodes",
            episodes,
            f"must be <= {MAX_EPISODES:,} (opsrl.agents.evaluate.MAX_EPISODES)",
        )
    t = get_task(task)
    process = (backend or t.default_backend) in t.process_backends
    chunk = 1 if process else min(episodes, BATCH_EPISODES)
    cores: dict[int, BatchCore] = {}
    returns, lengths, failures = [], [], []
    for start in range(0, episodes, chunk):
        n_batch = min(chunk, episodes - start)
        if n_batch not in cores:
            cores[n_batch] = BatchCore(
                t,
                n_batch,
                obs_model=obs_model,
                backend=backend,
                ic=ic,
                shield=shield,
                **(task_params or {}),
            )
        core = cores[n_batch]
        r, n, f = _run_batch(policy, core, [seed + i for i in range(start, start + n_batch)])
        returns.append(r)
        lengths.append(n)
        failures.append(f)
    names = core.failure_names(np.concatenate(failures))
    return EvalResult(
        policy.name,
        t.name,
        ic,
        np.concatenate(returns).tolist(),
        [str(n) for n in names],
        np.concatenate(lengths).tolist(),
    )


def _run_batch(
    policy: Policy, core: BatchCore, seeds: list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One episode per spacecraft of ``core``; returns (returns, lengths, failure codes)."""
    n = core.n_envs
    core.seed(list(seeds))
    obs = core.reset()
    active = np.ones(n, dtype=bool)
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=np.int64)
    failures = np.zeros(n, dtype=np.int64)
    while active.any():
        out = core.step(policy.act(obs, core.t.copy()))
        returns += np.where(active, out.reward, 0.0)
        done = (out.terminated | out.truncated) & active
        lengths[done] = out.episode_length[done]
        failures[done] = out.failure[done]
        active &= ~done
        obs = out.obs
    return returns, lengths, failures
