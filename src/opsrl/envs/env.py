"""``OpsEnv``: a Gymnasium environment over any opsrl task (the batch path with N = 1)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from opsrl.envs.core import BatchCore
from opsrl.tasks.base import Params, Task


def resolve_shield(task: str | Task, shield: Any) -> Any:
    """The shield an environment runs behind (what ``gymnasium.make(id, shield=...)`` resolves).

    ``True`` is the task's default lambda = 1 shield
    (:func:`opsrl.envs.shielding.default_shield`), a shield object is used as is,
    ``None`` / ``False`` is none.
    """
    if shield is True:
        from opsrl.envs.shielding import default_shield

        return default_shield(task if isinstance(task, str) else task.name)
    return shield or None


class OpsEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Mode selection for one spacecraft (paper Sec. III.A: operations as a hybrid system).

    ## Action Space
    ``Discrete(n_modes)``: the operational mode held for the next decision interval, in the
    order of the task's ``mode_names`` (stationkeeping: 0 science, 1 orbit determination,
    2 orbit control; LEO: 0 science, 1 charge, 2 desaturation).

    ## Observation Space
    ``Box(-inf, inf, (dim,), float32)`` of the chosen ``obs_model``, one of the task's
    declared models (``Task.observations``; ``Task.obs_dims`` gives each ``dim``). The
    built-in tasks' models, all scaled and dimensionless:

    | task | model | dim | content |
    |---|---|---|---|
    | stationkeep | ``full`` | 18 | estimate (6) and reference (6) over a_ref, n a_ref; sigma (6) |
    | stationkeep | ``error_vector`` | 12 | error x_hat - x* (6) over L_obs, n L_obs; sigma (6) |
    | stationkeep | ``ldr`` | 4 | norms of the position/velocity error and of sigma |
    | leo | ``full`` | 13 | sigma_BR, sigma_BN, omega / 0.05 rad/s, wheels / limit, charge |
    | leo | ``ldr`` | 5 | abs(sigma_BR), abs(omega), max wheel / limit, charge, eclipse |

    Stationkeeping's sigma = sqrt(diag P) is the estimator's 1-sigma: the true state is never
    observed. :mod:`opsrl.tasks.stationkeep.dynamics` and :mod:`opsrl.tasks.leo.task` define
    each feature (paper Sec. III.A.1, Eqs. 17, 19).

    ## Rewards
    The task's reward for the decision, normalised so that a perfect episode scores at most 1:
    science mode only, 1 / n_decisions times a pointing or tracking score (stationkeeping
    paper Eq. 16: 1 / (1 + (|e_s| / L)^2); LEO Eq. 18: 1 / (1 + sigma^T sigma)). A failure
    gives -1 and ends the episode (Sec. IV.B normalisation).

    ## Starting State
    ``ic="random"`` (default): drawn by ``params.sample``; ``ic="demo"``: the task's fixed
    demonstration IC (``params.demonstration_ic()``, Table 4 for stationkeeping).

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
        """Start a new episode (``seed`` reseeds the environment's generator, as Gymnasium does).

        Returns:
            The first observation (dim,) and the state summary as Python scalars.
        """
        super().reset(seed=seed)
        self.core.rngs = [self.np_random]
        obs = self.core.reset()
        self._done = False
        return obs[0], self._info_from(self.core.summary())

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Hold mode ``action`` for one decision interval.

        Returns:
            ``(obs, reward, terminated, truncated, info)``; ``info`` holds the state summary, the
            mode applied, ``shield_intervened``, ``episode_interventions`` and ``failure_reason``
            (``""`` unless the episode failed).
        """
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
