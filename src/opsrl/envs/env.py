"""``OpsEnv``: a Gymnasium environment over any opsrl task (the batch path with N = 1)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from opsrl.envs.core import BatchCore
from opsrl.tasks.base import Params, Task


def resolve_shield(task: str | Task, shield: Any) -> Any:
    """The shield an environment runs behind: ``True`` is the task's default lambda = 1
    shield (:func:`opsrl.envs.shielding.default_shield`), a shield object is used as is,
    ``None`` / ``False`` is none. What ``gymnasium.make(id, shield=...)`` resolves.
    """
    if shield is True:
        from opsrl.envs.shielding import default_shield

        return default_shield(task if isinstance(task, str) else task.name)
    return shield or None


class OpsEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Mode selection for one spacecraft (paper Sec. III.A: operations as a hybrid system).

    ## Action Space
    ``Discrete(n_modes)``: the operational mode held for the next decision interval
    (stationkeeping: 0 science, 1 orbit determination, 2 orbit control).

    ## Observation Space
    ``Box(-inf, inf, (dim,), float32)`` of the chosen ``obs_model``; stationkeeping:

    | model | dim | content (scaled, dimensionless) |
    |---|---|---|
    | ``full`` | 18 | estimate (6) and reference (6) over a_ref and n a_ref; sigma (6) |
    | ``error_vector`` | 12 | control error x_hat - x* (6) over L_obs, n L_obs; sigma (6) |
    | ``ldr`` | 4 | norms of the position/velocity parts of the error and of sigma |

    sigma = sqrt(diag P), the estimator's 1-sigma. The true state is never observed.

    ## Rewards
    Science mode earns (1 / n_decisions) / (1 + (|e_s| / L)^2) at the end of the interval, so a
    perfect episode scores at most 1; a failure gives -1 and ends the episode (paper Eq. 16,
    Sec. IV.B normalisation).

    ## Starting State
    ``ic="random"`` (default): drawn by ``params.sample``; ``ic="demo"``: the fixed
    demonstration IC of Table 4.

    ## Episode End
    Terminated on failure (``info["failure_reason"]`` names it); truncated after
    ``n_decisions`` decisions.

    ## Shield
    ``shield=True`` applies the task's default post-posed shield (paper Fig. 2), a shield
    object (e.g. from :func:`opsrl.envs.shield_workflow.task_shield_from_file`) that one; ``info``
    then reports ``shield_intervened`` and ``episode_interventions``.

    ## Arguments
    ``task`` (registered name), ``obs_model``, ``params`` (a task Params), ``ic``,
    ``backend`` (task backend name), and any task parameter as a keyword (e.g.
    ``j2_scale=10``).

    ## Version History
    * v0: initial version.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        task: str = "stationkeep",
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
            1,
            obs_model=obs_model,
            params=params,
            backend=backend,
            ic=ic,
            autoreset=False,
            shield=resolve_shield(task, shield),
            **param_overrides,
        )
        self.task = self.core.task
        self.params = self.core.params
        self.action_space = spaces.Discrete(self.task.n_modes)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), np.float32)
        self.render_mode = render_mode
        self._done = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.core.rngs = [self.np_random]
        obs = self.core.reset()
        self._done = False
        return obs[0], self._info_from(self.core.summary())

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("episode has ended: call reset()")
        out = self.core.step([action])
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        self._done = terminated or truncated
        info = self._info_from(out.info)
        info["failure_reason"] = str(self.core.failure_names(out.failure)[0])
        # running count (the core zeroes its own at auto-reset, which single envs don't use)
        info["episode_interventions"] = int(self.core.ep_interventions[0])
        return out.obs[0], float(out.reward[0]), terminated, truncated, info

    @staticmethod
    def _info_from(arrays: dict[str, Any]) -> dict[str, Any]:
        return {k: np.asarray(v)[0].item() for k, v in arrays.items()}
