"""The Mars stationkeeping task: its declaration and its batched backend.

Modes (actions): 0 science (Mission), 1 orbit determination, 2 orbit control (paper Eq. 16).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from opsrl.tasks.base import EnvId, StartStates, StepOut, Task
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
        return BatchState(
            np.stack([ic.x_true for ic in ics]),
            np.stack([ic.x_ref for ic in ics]),
            np.stack([ic.x_est for ic in ics]),
            p0,
            np.zeros(len(ics)),
            np.sqrt(np.sum(p0[:, :3], axis=-1)),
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
            fixed = (np.asarray(modes) == dynamics.ORBIT_DETERMINATION) & ~np.asarray(
                info["mode_inoperative"], dtype=bool
            )
            age = np.where(fixed, 0.0, np.asarray(clock[0], dtype=float) + 1.0)
            fix = np.where(fixed, np.asarray(info["sigma_pos_km"]), clock[1])
            result = BatchState(*new, age, fix)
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
        if cache is not None and cache[0] is state:
            info = cache[1]
            out = {k: info[k] for k in ("state_error_km", "control_error_km", "sigma_pos_km")}
        else:
            es = dynamics.norm3(state.x_true - state.x_ref, np)
            ec = dynamics.norm3(state.x_est - state.x_ref, np)
            sig = np.sqrt(np.sum(state.p_diag[:, :3], axis=-1))
            out = {"state_error_km": es, "control_error_km": ec, "sigma_pos_km": sig}
        if isinstance(state, BatchState):
            out["decisions_since_fix"] = np.asarray(state.od_age, dtype=float)
            out["fix_sigma_pos_km"] = np.asarray(state.fix_sigma, dtype=float)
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
        start_states=StartStates(
            "opsrl.tasks.stationkeep:start_state.schema.json",
            "opsrl.tasks.stationkeep.start_state:load",
            "opsrl.tasks.stationkeep.start_state:dump",
        ),
    )
