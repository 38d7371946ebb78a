"""Batched environments: a Gymnasium ``VectorEnv`` and a stable-baselines3 ``VecEnv``.

Both step all N spacecraft with one backend call (no per-env Python stepping, no
subprocesses) and reset finished episodes in the same step.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from opsrl.envs.core import BatchCore
from opsrl.envs.env import resolve_shield
from opsrl.tasks.base import Params


def _seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, int):
        return [seed + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"expected {n} seeds, got {len(seeds)}")
    return seeds


class OpsVectorEnv(gymnasium.vector.VectorEnv):
    """N spacecraft of one task as a Gymnasium vector environment.

    Made by ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``. Same-step
    auto-reset: ``info["final_obs"]`` and ``info["_final_obs"]`` carry the last observation of
    episodes that ended. ``reset(seed=s)`` seeds spacecraft i with s + i, like N ``OpsEnv``
    seeded s + i. Spaces, rewards and episode ends are the task's (see
    :class:`~opsrl.envs.env.OpsEnv`).
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        task: str = "stationkeep",
        num_envs: int = 1,
        obs_model: str = "ldr",
        params: Params | None = None,
        ic: str | None = None,
        backend: str | None = None,
        render_mode: str | None = None,
        shield: Any = None,
        **param_overrides: Any,
    ) -> None:
        self.core = BatchCore(
            task,
            num_envs,
            obs_model=obs_model,
            params=params,
            backend=backend,
            ic=ic,
            shield=resolve_shield(task, shield),
            **param_overrides,
        )
        self.num_envs = num_envs
        self.task = self.core.task
        self.params = self.core.params
        self.single_action_space = spaces.Discrete(self.task.n_modes)
        self.action_space = spaces.MultiDiscrete([self.task.n_modes] * num_envs)
        self.single_observation_space = spaces.Box(
            -np.inf, np.inf, (self.core.obs_dim,), np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.render_mode = render_mode

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all N spacecraft; ``seed=s`` seeds spacecraft i with s + i (or a list, one each).

        Returns:
            Observations (N, dim) and the summary arrays, each with its ``_key`` mask.
        """
        if seed is not None:
            self.core.seed(_seeds(seed, self.num_envs))
        obs = self.core.reset()
        return obs, self._with_masks(self.core.summary())

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One decision for all N spacecraft; finished episodes reset in the same step.

        Returns:
            ``(obs, rewards, terminated, truncated, info)``, arrays over N; ``info`` adds
            ``failure_reason`` and, where episodes ended, ``final_obs``.
        """
        out = self.core.step(actions)
        info = self._with_masks(out.info)
        info["failure_reason"] = self.core.failure_names(out.failure)
        info["_failure_reason"] = out.failure > 0
        if out.final_obs is not None:
            done = out.terminated | out.truncated
            info["final_obs"] = out.final_obs
            info["_final_obs"] = done
        return out.obs, out.reward, out.terminated, out.truncated, info

    def _with_masks(self, arrays: dict[str, Any]) -> dict[str, Any]:
        info: dict[str, Any] = {}
        ones = np.ones(self.num_envs, dtype=bool)
        for k, v in arrays.items():
            info[k] = np.asarray(v)
            info["_" + k] = ones
        return info


class OpsSB3VecEnv(VecEnv):
    """stable-baselines3 ``VecEnv`` over the batched backend: one backend call per step.

    Done environments carry ``terminal_observation``, ``TimeLimit.truncated`` and an
    ``episode`` dict (``r``, ``l``, ``t``, as SB3's Monitor writes) in their info.
    """

    def __init__(self, core: BatchCore) -> None:
        self.core = core
        obs_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), np.float32)
        super().__init__(core.n_envs, obs_space, spaces.Discrete(core.task.n_modes))
        self._actions: np.ndarray | None = None
        self._t0 = time.time()

    def reset(self) -> VecEnvObs:
        """Reset all N spacecraft (seeded by :meth:`seed` if it was called)."""
        if any(s is not None for s in self._seeds):
            self.core.seed(list(self._seeds))
        self._reset_seeds()
        return self.core.reset()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step all N spacecraft with the stored actions (one backend call).

        Returns:
            ``(obs, rewards float32, dones, infos)``; the info of a finished episode holds
            ``terminal_observation``, ``TimeLimit.truncated``, ``episode``, ``failure_reason`` and
            ``shield_interventions``.
        """
        out = self.core.step(self._actions)
        done = out.terminated | out.truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            reasons = self.core.failure_names(out.failure)
            elapsed = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(done):
                assert out.final_obs is not None
                infos[i] = {
                    "terminal_observation": out.final_obs[i],
                    "TimeLimit.truncated": bool(out.truncated[i]),
                    "episode": {
                        "r": float(out.episode_return[i]),
                        "l": int(out.episode_length[i]),
                        "t": elapsed,
                    },
                    "failure_reason": str(reasons[i]),
                    "shield_interventions": int(out.episode_interventions[i]),
                }
        return out.obs, out.reward.astype(np.float32), done, infos

    def close(self) -> None:
        """Nothing to release (no subprocesses, no files)."""
        return None

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The core's attribute, once per requested index (``render_mode`` is None)."""
        value = None if attr_name == "render_mode" else getattr(self.core, attr_name)
        return [value] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set the attribute on the shared core (all spacecraft at once)."""
        setattr(self.core, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        """Only ``action_masks`` (sb3-contrib MaskablePPO's hook): the shield's (N, A) masks."""
        if method_name == "action_masks":  # sb3-contrib MaskablePPO's hook
            return list(self.core.action_masks()[self._indices(indices)])
        raise NotImplementedError(f"OpsSB3VecEnv has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """False for every index: the batch has no per-env Gymnasium wrappers."""
        return [False] * len(self._indices(indices))

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)
