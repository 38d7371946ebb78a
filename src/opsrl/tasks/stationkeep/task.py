"""The Mars stationkeeping task: its declaration and its batched backend.

Modes (actions): 0 science (Mission), 1 orbit determination, 2 orbit control (paper Eq. 16).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from opsrl.tasks.base import (
    CompareBudget,
    EnvId,
    RobustnessAxis,
    StartStates,
    StepOut,
    StudyPresets,
    Task,
)
from opsrl.tasks.stationkeep import dynamics
from opsrl.tasks.stationkeep.params import StationkeepIC, StationkeepParams
from opsrl.xp import jax_numpy


class BatchState(NamedTuple):
    """The backend's state: the dynamics' :class:`~.dynamics.StationkeepState` plus the clock.

    ``od_age`` (N,) counts the decisions since the estimate was last fixed: by an orbit
    determination that converged (the covariance collapsed to P+, Eq. 15), or, before the
    first, since the episode start (the initial estimate and its P0). ``fix_sigma`` (N,) is
    the position 1-sigma [km] of that fix (sqrt(trace P_rr) right after it). The spacecraft
    knows both on board (its own mode history and filter); they are what the ``od_clock``
    shield abstraction reads (``decisions_since_fix``, ``fix_sigma_pos_km`` in the summary,
    :mod:`.shield`).
    """

    x_true: Any
    x_ref: Any
    x_est: Any
    p_diag: Any
    od_age: Any
    fix_sigma: Any


def start_clock(x_true: Any, x_ref: Any, x_est: Any, p_diag: Any, xp: Any) -> BatchState:
    """A batch at its episode start: clock 0, fixed by the initial estimate (sigma of P0)."""
    n = p_diag.shape[0]
    return BatchState(
        x_true, x_ref, x_est, p_diag, xp.zeros(n), xp.sqrt(xp.sum(p_diag[:, :3], axis=-1))
    )


def advance_clock(
    od_age: Any, fix_sigma: Any, modes: Any, info: dict[str, Any], xp: Any
) -> tuple[Any, Any]:
    """The fix clock after one decision: an orbit determination that converged resets it.

    ``info`` is the dynamics step's (``mode_inoperative``, ``sigma_pos_km``); returns the new
    (``od_age``, ``fix_sigma``) (:class:`BatchState`).
    """
    fixed = (xp.asarray(modes) == dynamics.ORBIT_DETERMINATION) & ~xp.asarray(
        info["mode_inoperative"], dtype=bool
    )
    age = xp.where(fixed, 0.0, xp.asarray(od_age, dtype=float) + 1.0)
    fix = xp.where(fixed, xp.asarray(info["sigma_pos_km"]), fix_sigma)
    return age, fix


def state_summary(state: BatchState | dynamics.StationkeepState, xp: Any) -> dict[str, Any]:
    """The summary keys (km, decisions) of a state; with a :class:`BatchState`, its clock.

    ``state_error_km``, ``control_error_km``, ``sigma_pos_km`` and, for a batch state,
    ``decisions_since_fix`` and ``fix_sigma_pos_km`` (what the shields' abstractions read).
    """
    out = {
        "state_error_km": dynamics.norm3(state.x_true - state.x_ref, xp),
        "control_error_km": dynamics.norm3(state.x_est - state.x_ref, xp),
        "sigma_pos_km": xp.sqrt(xp.sum(state.p_diag[:, :3], axis=-1)),
    }
    if isinstance(state, BatchState):
        out.update(_clock_summary(state, xp))
    return out


def _clock_summary(state: BatchState, xp: Any) -> dict[str, Any]:
    return {
        "decisions_since_fix": xp.asarray(state.od_age, dtype=float),
        "fix_sigma_pos_km": xp.asarray(state.fix_sigma, dtype=float),
    }


class StationkeepBackend:
    """Batched backend over the pure functions of :mod:`.dynamics`.

    ``array="jax"`` jits the step (float64) with JAX: the same functions, compiled once per
    batch size; ``array="numpy"`` runs them eagerly. Inputs and outputs are numpy either way.
    The state is a :class:`BatchState`; a bare :class:`~.dynamics.StationkeepState` (as the
    JAX trainer builds) also steps, without the clock, and comes back bare.
    """

    def __init__(self, params: StationkeepParams, n_envs: int, array: str = "auto") -> None:
        self.params = params
        self.n_envs = n_envs
        self.consts = dynamics.make_consts(params)
        if array == "auto":
            array = "jax" if jax_numpy() is not None else "numpy"
        self.array = array
        if array == "jax":
            self._step = _jitted_step(params)
        elif array == "numpy":
            self._step = functools.partial(_step_observe, params=params, consts=self.consts, xp=np)
        else:
            raise ValueError(f"array={array!r}: expected 'auto', 'numpy' or 'jax'")

    def initial_state(self, ics: Sequence[StationkeepIC]) -> BatchState:
        """Stacked truth, reference and estimate of ``ics``, initial covariance, clock 0."""
        p0 = np.broadcast_to(self.params.p0_diag, (len(ics), 6)).copy()
        return start_clock(
            np.stack([ic.x_true for ic in ics]),
            np.stack([ic.x_ref for ic in ics]),
            np.stack([ic.x_est for ic in ics]),
            p0,
            np,
        )

    def step(
        self,
        state: BatchState | dynamics.StationkeepState,
        modes: NDArray[np.int64],
        noise: NDArray[np.float64],
        obs_model: str,
    ) -> tuple[Any, StepOut]:
        """One decision for all N spacecraft (paper Eqs. 13-16).

        Args:
            state: the batch state.
            modes: (N,) modes.
            noise: (N, noise_dim) standard normals (used by orbit determination).
            obs_model: observation model of the returned observation.

        Returns:
            The new state (of the type given) and its StepOut (reward, failure code, info,
            observation).
        """
        clock = state[4:] if isinstance(state, BatchState) else None
        dyn = dynamics.StationkeepState(*state[:4])
        if self.array == "jax":
            # one (N, K) array crosses from JAX to numpy; the parts are views of it
            packed = np.asarray(self._step(dyn, modes, noise, obs_model=obs_model))
            new = dynamics.StationkeepState(*(packed[:, 6 * i : 6 * i + 6] for i in range(4)))
            reward, failure = packed[:, 24], packed[:, 25].astype(np.int64)
            info = {k: packed[:, 26 + i] for i, k in enumerate(_INFO_KEYS)}
            info["mode_inoperative"] = info["mode_inoperative"] > 0.5
            obs = packed[:, 26 + len(_INFO_KEYS) :].astype(np.float32)
        else:
            new, reward, failure, info, obs = self._step(dyn, modes, noise, obs_model=obs_model)
        result: BatchState | dynamics.StationkeepState = new
        if clock is not None:
            result = BatchState(*new, *advance_clock(clock[0], clock[1], modes, info, np))
        self._cache = (result, info)
        return result, StepOut(reward, failure, info, obs)

    def observe(self, state: dynamics.StationkeepState, obs_model: str) -> NDArray[np.float32]:
        """Observation (N, dim) of ``obs_model``: on-board knowledge only."""
        return np.asarray(dynamics.observe(state, obs_model, self.params, np), dtype=np.float32)

    def summary(self, state: BatchState | dynamics.StationkeepState) -> dict[str, Any]:
        """State, control and 1-sigma errors [km] (N,), cached for the last stepped state.

        With a :class:`BatchState`, also its clock: ``decisions_since_fix`` and
        ``fix_sigma_pos_km`` [km] (N,) (a bare dynamics state has none).
        """
        cache = getattr(self, "_cache", None)
        if cache is None or cache[0] is not state:
            return state_summary(state, np)
        info = cache[1]
        out = {k: info[k] for k in ("state_error_km", "control_error_km", "sigma_pos_km")}
        if isinstance(state, BatchState):
            out.update(_clock_summary(state, np))
        return out


def _step_observe(
    state: dynamics.StationkeepState,
    modes: Any,
    noise: Any,
    obs_model: str,
    params: StationkeepParams,
    consts: dynamics.Consts,
    xp: Any,
) -> tuple[Any, ...]:
    new, reward, failure, info = dynamics.step(state, modes, noise, consts, xp)
    obs = dynamics.observe(new, obs_model, params, xp).astype(xp.float32)
    return new, reward, failure, info, obs


@functools.lru_cache(maxsize=64)
def _jitted_step(params: StationkeepParams) -> Any:
    """One jitted step per parameter set, shared by all backends (JAX caches per shape)."""
    jnp = jax_numpy()
    if jnp is None:
        raise RuntimeError("array='jax' needs jax installed")
    import jax

    def packed(state: Any, modes: Any, noise: Any, obs_model: str) -> Any:
        new, reward, failure, info, obs = _step_observe(
            state, modes, noise, obs_model, params, dynamics.make_consts(params), jnp
        )
        cols = [info[k].astype(jnp.float64)[:, None] for k in _INFO_KEYS]
        return jnp.concatenate(
            [
                *new,
                reward[:, None],
                failure[:, None].astype(jnp.float64),
                *cols,
                obs.astype(jnp.float64),
            ],
            axis=1,
        )

    return jax.jit(packed, static_argnames="obs_model")


_INFO_KEYS = (
    "state_error_km",
    "control_error_km",
    "estimation_error_km",
    "mode_inoperative",
    "sigma_pos_km",
)


# What the studies need (paper Tables 4-6). compare's budgets: quick, PPO 300k decisions per
# run and 60 GA generations (24 x 8 x 100 x 61 = 1.17M decisions), 100 episodes per agent and IC
# set (3.3 min on a 2-core machine at load average 6-8); paper, 1M PPO decisions (Table 3) and
# ~10x PPO's interactions for the GA (300 x 24 x 8 x 100 = 5.8M; Fig. 9: the GA needs 10-100x).
PRESETS = StudyPresets(
    compare={
        # quick: 5 jax seeds, the GA (60 generations) over 3; paper 10 and 5
        "quick": CompareBudget(300_000, 60, process_episodes=2, seeds=5, ga_seeds=3),
        "paper": CompareBudget(1_000_000, 300, process_episodes=10, seeds=10, ga_seeds=5),
    },
    # Table 5: J2 and process-noise scale, 0.1x..100x on log axes, nominal 1x
    robustness_axes=(
        RobustnessAxis("j2_scale", 0.1, 100.0, True, 1.0),
        RobustnessAxis("q_scale", 0.1, 100.0, True, 1.0),
    ),
    # Table 6: the full state, the error vector and the low-dimensional representation
    intrinsic_dim_obs_models=("full", "error_vector", "ldr"),
    # Table 4 (mean over 100 runs), demonstration and random ICs
    paper_table4={
        "heuristic": (0.0001779, 0.002402),
        "GA timeline": (0.1513, 0.1445),
        "PPO": (0.2983, 0.3001),
        "shielded PPO": (0.2955, 0.2919),
    },
)


def make_task() -> Task:
    """The stationkeeping task (listed in :data:`opsrl.tasks.BUILTIN_TASKS`)."""
    return Task(
        name="stationkeep",
        mode_names=("science", "orbit_determination", "orbit_control"),
        observations=dynamics.OBSERVATIONS,
        failure_reasons=dynamics.FAILURE_REASONS,
        params_type=StationkeepParams,
        backends={
            "default": StationkeepBackend,
            "numpy": functools.partial(StationkeepBackend, array="numpy"),
            "jax": functools.partial(StationkeepBackend, array="jax"),
        },
        default_backend="default",
        noise_dim=6,
        noise_modes=frozenset({dynamics.ORBIT_DETERMINATION}),
        safety_model_factory="opsrl.tasks.stationkeep.shield:safety_model",
        env_ids=(EnvId("opsrl/Stationkeep-v0"),),
        functional="opsrl.tasks.stationkeep.functional:make_functional",
        presets=PRESETS,
        start_states=StartStates(
            "opsrl.tasks.stationkeep:start_state.schema.json",
            "opsrl.tasks.stationkeep.start_state:load",
            "opsrl.tasks.stationkeep.start_state:dump",
        ),
    )
