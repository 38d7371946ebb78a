"""The one batched stepping loop under every environment adapter.

:class:`BatchCore` owns a task backend, one seeded ``numpy.random.Generator`` per spacecraft,
episode bookkeeping and same-step auto-reset. ``OpsEnv`` (Gymnasium, N = 1), ``OpsVectorEnv``
(Gymnasium vector) and ``OpsSB3VecEnv`` (stable-baselines3) are thin views of it, so a single
environment is the batch path with N = 1.

Per-spacecraft generators make a batched run identical to N single runs seeded the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from opsrl.tasks.base import ConfigError, Params, Task, get_task

if TYPE_CHECKING:
    from opsrl.shields.protocol import RuntimeShield


@dataclass
class BatchStep:
    """Result of one batched step (all arrays (N, ...))."""

    obs: NDArray[np.float32]
    reward: NDArray[np.float64]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    failure: NDArray[np.int64]
    info: dict[str, NDArray[Any]]
    final_obs: NDArray[np.float32] | None  # obs at episode end for done envs (before reset)
    episode_return: NDArray[np.float64]  # returns of episodes that just ended (else 0)
    episode_length: NDArray[np.int64]
    episode_interventions: NDArray[np.int64]  # shield interventions of episodes that ended


def resolve_params(
    task: Task, params: Params | None, ic: str | None, overrides: dict[str, Any] | None
) -> Params:
    """Task parameters from an optional base, an IC choice ('demo'|'random') and overrides."""
    base = params if params is not None else task.params_type.nominal()
    changes = dict(overrides or {})
    if ic is not None:
        if ic not in ("demo", "random"):
            raise ConfigError("ic", ic, "must be 'demo' or 'random'")
        changes["ic"] = ic
    return base.replace(**changes) if changes else base


class BatchCore:
    """Batched episodes of one task with auto-reset (see module docstring)."""

    def __init__(
        self,
        task: str | Task,
        n_envs: int,
        obs_model: str = "ldr",
        params: Params | None = None,
        backend: str | None = None,
        ic: str | None = None,
        autoreset: bool = True,
        shield: RuntimeShield | None = None,
        intervention_penalty: float = 0.0,
        **param_overrides: Any,
    ) -> None:
        self.task = get_task(task) if isinstance(task, str) else task
        if not isinstance(n_envs, int) or n_envs < 1:
            raise ConfigError("num_envs", n_envs, "must be a positive integer")
        self.task.check_obs_model(obs_model)
        self.params = resolve_params(self.task, params, ic, param_overrides)
        self.n_envs = n_envs
        self.obs_model = obs_model
        self.obs_dim = self.task.obs_dims[obs_model]
        self.autoreset = autoreset
        self.backend = self.task.make_backend(self.params, n_envs, backend)
        self.max_steps = int(self.params.n_decisions)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n_envs)]
        self._noise_modes = np.zeros(self.task.n_modes, dtype=bool)
        self._noise_modes[list(self.task.noise_modes)] = True
        self.state: Any = None
        self._summary: dict[str, NDArray[Any]] | None = None
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.ep_return = np.zeros(n_envs)
        self.ep_interventions = np.zeros(n_envs, dtype=np.int64)
        if shield is True:
            raise TypeError(
                "BatchCore takes a shield object (filter, mask) or None; shield=True is "
                "resolved by OpsEnv / OpsVectorEnv (opsrl.envs.env.resolve_shield)"
            )
        self.shield: RuntimeShield | None = shield or None
        self.intervention_penalty = float(intervention_penalty)

    # -- seeding and reset ---------------------------------------------------------------
    def seed(self, seeds: list[int | None]) -> None:
        """One generator per spacecraft, seeded as gymnasium seeds a single env."""
        self.rngs = [seeding.np_random(s)[0] for s in seeds]

    def _initial(self, idx: NDArray[np.int64]) -> Any:
        ics = [self.params.sample(self.rngs[i]) for i in idx]
        return self.backend.initial_state(ics)

    def reset(self, ics: list[Any] | None = None) -> NDArray[np.float32]:
        """Start N new episodes.

        Args:
            ics: one initial condition per spacecraft; by default each is drawn by
                ``params.sample`` with that spacecraft's generator.

        Returns:
            The first observations (N, dim) float32.
        """
        if ics is not None:
            if len(ics) != self.n_envs:
                raise ValueError(f"expected {self.n_envs} initial conditions, got {len(ics)}")
            self.state = self.backend.initial_state(list(ics))
        else:
            self.state = self._initial(np.arange(self.n_envs))
        self._summary = None
        self.t[:] = 0
        self.ep_return[:] = 0.0
        self.ep_interventions[:] = 0
        return self.backend.observe(self.state, self.obs_model)

    # -- stepping ------------------------------------------------------------------------
    def check_actions(self, actions: Any) -> NDArray[np.int64]:
        """The actions as (N,) int64 modes; ValueError if not N integers in ``[0, n_modes)``."""
        a = np.asarray(actions).reshape(-1)
        if a.shape[0] != self.n_envs:
            raise ValueError(f"expected {self.n_envs} actions, got {a.shape[0]}")
        if not np.issubdtype(a.dtype, np.integer):
            if not np.all(np.equal(np.mod(a, 1), 0)):
                raise ValueError(f"actions must be integers, got {a}")
        a = a.astype(np.int64)
        if np.any((a < 0) | (a >= self.task.n_modes)):
            raise ValueError(f"actions must be in [0, {self.task.n_modes}), got {a}")
        return a

    def step(self, actions: Any) -> BatchStep:
        """Advance every spacecraft one decision interval under ``actions``.

        The shield (if any) first replaces disallowed modes (post-posed, paper Fig. 2); the
        intervention penalty is then subtracted from the reward. Finished episodes are reset in the
        same step when ``autoreset`` is on (their last observation in ``final_obs``).

        Args:
            actions: N modes (anything :meth:`check_actions` accepts).

        Returns:
            A :class:`BatchStep` with the observations, rewards, termination and truncation flags,
            failure codes, info arrays and the returns, lengths and interventions of episodes that
            ended.
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        modes = self.check_actions(actions)
        intervened = np.zeros(self.n_envs, dtype=bool)
        if self.shield is not None:  # post-posed shield (paper Fig. 2)
            modes, intervened = self.shield.filter(self.summary(), modes)
            self.ep_interventions += intervened
        noise = np.zeros((self.n_envs, self.task.noise_dim))
        if self.task.noise_dim:
            for i in np.flatnonzero(self._noise_modes[modes]):
                noise[i] = self.rngs[i].standard_normal(self.task.noise_dim)
        self.state, out = self.backend.step(self.state, modes, noise, self.obs_model)
        self.t += 1
        reward = np.asarray(out.reward, dtype=np.float64)
        if self.intervention_penalty:
            reward = reward - self.intervention_penalty * intervened
        failure = np.asarray(out.failure, dtype=np.int64)
        self.ep_return += reward
        terminated = failure > 0
        truncated = (self.t >= self.max_steps) & ~terminated
        obs = out.obs
        done = terminated | truncated
        ep_ret = np.where(done, self.ep_return, 0.0)
        ep_len = np.where(done, self.t, 0)
        ep_int = np.where(done, self.ep_interventions, 0)
        self._summary = self.backend.summary(self.state)
        info = {**out.info, **self._summary}
        info["mode"] = modes
        info["shield_intervened"] = intervened
        final_obs = None
        if self.autoreset and done.any():
            idx = np.flatnonzero(done)
            final_obs = obs.copy()
            self.state = _scatter(self.state, self._initial(idx), idx)
            self._summary = None
            obs = np.where(done[:, None], self.backend.observe(self.state, self.obs_model), obs)
            self.t[idx] = 0
            self.ep_return[idx] = 0.0
            self.ep_interventions[idx] = 0
        return BatchStep(
            obs, reward, terminated, truncated, failure, info, final_obs, ep_ret, ep_len, ep_int
        )

    def summary(self) -> dict[str, NDArray[Any]]:
        """Plain-data summary of the current state (cached until the state changes)."""
        if self._summary is None:
            self._summary = self.backend.summary(self.state)
        return self._summary

    def action_masks(self) -> NDArray[np.bool_]:
        """(N, A) modes the shield allows in the current state (all, without a shield)."""
        if self.shield is None:
            return np.ones((self.n_envs, self.task.n_modes), dtype=bool)
        return self.shield.mask(self.summary())

    def failure_names(self, failure: NDArray[np.int64]) -> NDArray[np.object_]:
        """Failure reason names of failure codes (N,): ``""`` for code 0, else the reason."""
        reasons = np.array(["", *self.task.failure_reasons[1:]], dtype=object)
        return reasons[failure]


def _scatter(template: Any, fresh: Any, idx: NDArray[np.int64]) -> Any:
    """A full-batch state holding ``fresh`` rows at ``idx`` (other rows copied from template)."""
    out = []
    for a, b in zip(template, fresh, strict=True):
        full = np.array(a, copy=True)
        full[idx] = b
        out.append(full)
    return type(template)(*out)
