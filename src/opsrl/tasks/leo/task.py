"""The LEO attitude and health task: declaration, shared observations, both backends.

Modes (actions, paper Eq. 17): 0 science (nadir pointing), 1 charge (sun pointing),
2 desaturation (sun pointing + thruster momentum dumping).

Both backends reduce their state to the same plain-data *summary* (``LEOSummary``), and the
observation models are functions of that summary only, so an agent trained on the surrogate
sees exactly the same kind of input on Basilisk:

* ``full`` (Eq. 17, 13 values): sigma_BR w.r.t. nadir (3), sigma_BN (3), omega_BN / 0.05 rad/s
  (3), wheel speeds / limit (3), stored charge / capacity (1);
* ``ldr`` (Eq. 19, 5 values): abs(sigma_BR), abs(omega_BN) / 0.05 rad/s, largest wheel speed /
  limit, charge / capacity, eclipse flag.

The attitude error is taken w.r.t. the science (nadir) reference in every mode, since it is
what the reward (Eq. 18) scores; body rates are scaled by Table 1's operational limit. The
wheel "norm" of Eq. 19 is the largest wheel speed, the quantity the failure rule and the
Table 1 thresholds apply to.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, NamedTuple, cast

import numpy as np
from numpy.typing import NDArray

from opsrl.tasks.base import (
    CompareBudget,
    ConfigError,
    EnvId,
    RobustnessAxis,
    StartStates,
    StepOut,
    StudyPresets,
    Task,
    Tool,
)
from opsrl.tasks.leo.params import MODE_NAMES, LEOInitialCondition, LEOParams
from opsrl.tasks.observation import Feature, ObservationModels, Quantity, Readout
from opsrl.xp import jax_numpy

FAILURE_REASONS = ("none", "battery_empty", "wheel_overspeed")
RATE_SCALE_RAD_S = 0.05  # Table 1 operational body-rate limit


class LEOSummary(NamedTuple):
    """Plain-data state summary shared by both backends (arrays (N, ...))."""

    sigma_BR_nadir: Any  # (N, 3) MRP error w.r.t. nadir
    sigma_BN: Any  # (N, 3) MRP attitude
    omega_BN_rad_s: Any  # (N, 3) body rate, body frame
    wheel_speed_rpm: Any  # (N, 3)
    stored_charge_wh: Any  # (N,)
    eclipse: Any  # (N,) 1.0 in shadow


OBSERVATIONS = ObservationModels(
    quantities=(
        Quantity("sigma_BR_nadir", 3, "MRP"),
        Quantity("sigma_BN", 3, "MRP"),
        Quantity("omega_BN_rad_s", 3, "rad/s"),
        Quantity("wheel_speed_rpm", 3, "rpm"),
        Quantity("stored_charge_wh", 1, "Wh"),
        Quantity("eclipse", 1, "1 in shadow"),
    ),
    models={
        "full": (
            Feature("sigma_BR_nadir"),
            Feature("sigma_BN"),
            Feature("omega_BN_rad_s", scale=RATE_SCALE_RAD_S),
            Feature("wheel_speed_rpm", scale="wheel_speed_limit_rpm"),
            Feature("stored_charge_wh", scale="battery_capacity_wh"),
        ),
        "ldr": (
            Feature("sigma_BR_nadir", "norm"),
            Feature("omega_BN_rad_s", "norm", RATE_SCALE_RAD_S),
            Feature("wheel_speed_rpm", "max_abs", "wheel_speed_limit_rpm"),
            Feature("stored_charge_wh", scale="battery_capacity_wh"),
            Feature("eclipse"),
        ),
    },
    readouts=(
        Readout("omega_BN_norm_rad_s", "omega_BN_rad_s", "norm"),
        Readout("wheel_speed_max_rpm", "wheel_speed_rpm", "max_abs"),
        Readout("stored_charge_wh", "stored_charge_wh"),
    ),
)
"""The observation models of the module docstring; readouts are the shield's variables."""


def observe(s: LEOSummary, obs_model: str, p: LEOParams, xp: Any) -> Any:
    """Observation of a summary (see the module docstring); float64, callers cast."""
    if obs_model not in OBSERVATIONS.models:
        raise ValueError(f"obs_model={obs_model!r}: expected one of {sorted(OBSERVATIONS.models)}")
    return OBSERVATIONS.observe(s._asdict(), obs_model, p, xp)


def summary_dict(s: LEOSummary) -> dict[str, NDArray[Any]]:
    """Info-friendly summary: per-spacecraft scalars (norms) plus the raw vectors."""
    # Column arithmetic: numpy's reductions over a length-3 last axis cost ~4x as much (the
    # environment layer's share of a make_vec step at N = 4096, issue 10).
    sg, om = np.asarray(s.sigma_BR_nadir), np.asarray(s.omega_BN_rad_s)
    w = np.abs(np.asarray(s.wheel_speed_rpm))
    return {
        "sigma_BR_nadir_norm": np.sqrt(sg[..., 0] ** 2 + sg[..., 1] ** 2 + sg[..., 2] ** 2),
        "omega_BN_norm_rad_s": np.sqrt(om[..., 0] ** 2 + om[..., 1] ** 2 + om[..., 2] ** 2),
        "wheel_speed_max_rpm": np.maximum(np.maximum(w[..., 0], w[..., 1]), w[..., 2]),
        "stored_charge_wh": np.asarray(s.stored_charge_wh),
        "eclipse": np.asarray(s.eclipse),
    }


class BasiliskBackend:
    """The Basilisk simulation (``BasiliskLEOSim``) as a task backend.

    Basilisk runs one simulation per process, so this backend holds exactly one spacecraft;
    parallel training uses subprocess vector environments (``--backend basilisk``). Its
    "state" is the summary of the live simulation.
    """

    def __init__(self, params: LEOParams, n_envs: int) -> None:
        if n_envs != 1:
            raise ConfigError(
                "num_envs",
                n_envs,
                "the basilisk backend runs one simulation "
                "per process; use subprocess vector environments for more",
            )
        try:
            from opsrl.tasks.leo.basilisk import BasiliskLEOSim
        except ImportError as e:  # pragma: no cover - depends on the install
            raise ConfigError(
                "backend", "basilisk", "needs Basilisk: pip install 'opsrl[leo]' (bsk)"
            ) from e
        self.params = params
        self.sim = BasiliskLEOSim(params, record_trace=False)

    @staticmethod
    def _as_state(d: dict[str, Any]) -> LEOSummary:
        return LEOSummary(
            np.asarray(d["sigma_BR_nadir"], dtype=float)[None],
            np.asarray(d["sigma_BN"], dtype=float)[None],
            np.asarray(d["omega_BN_rad_s"], dtype=float)[None],
            np.asarray(d["wheel_speed_rpm"], dtype=float)[None],
            np.array([float(d["stored_charge_wh"])]),
            np.array([float(d["eclipse"])]),
        )

    def initial_state(self, ics: Sequence[LEOInitialCondition]) -> LEOSummary:
        """Reset the one simulation to ``ics[0]`` (ValueError for more than one)."""
        if len(ics) != 1:
            raise ValueError("the basilisk backend simulates one spacecraft")
        return self._as_state(self.sim.reset(ics[0]))

    def step(
        self,
        state: LEOSummary,
        modes: NDArray[np.int64],
        noise: NDArray[np.float64],
        obs_model: str,
    ) -> tuple[LEOSummary, StepOut]:
        """One decision of the simulation in mode ``modes[0]`` (Basilisk holds one spacecraft).

        Returns:
            The new summary state and its StepOut (reward, failure code, summary, observation).
        """
        d = self.sim.step(int(modes[0]))
        new = self._as_state(d)
        failure = np.array([FAILURE_REASONS.index(d["failure_reason"] or "none")])
        obs = self.observe(new, obs_model)
        return new, StepOut(np.array([float(d["reward"])]), failure, summary_dict(new), obs)

    def observe(self, state: LEOSummary, obs_model: str) -> NDArray[np.float32]:
        """Observation (1, dim) of ``obs_model`` from the summary state."""
        return np.asarray(observe(state, obs_model, self.params, np), dtype=np.float32)

    def summary(self, state: LEOSummary) -> dict[str, NDArray[Any]]:
        """Plain-data summary (``LEOSummary`` fields plus derived keys) of the state."""
        return summary_dict(state)


class SurrogateBackend:
    """The calibrated mode-level surrogate (:mod:`.surrogate`), batched.

    ``array`` picks the implementation: ``"numba"`` (the compiled CPU kernel of
    :mod:`.surrogate_kernel`, fastest on CPU), ``"jax"`` (the reference program jitted by XLA),
    ``"numpy"`` (the reference program, slowest) or ``"auto"`` (numba when installed and the
    parameters are within its compiled limits, else jax, else numpy). All three give the same
    numbers to rounding (tests).
    """

    def __init__(self, params: LEOParams, n_envs: int, array: str = "auto") -> None:
        from opsrl.tasks.leo import surrogate

        if params.gravity_gradient:
            raise ConfigError(
                "gravity_gradient", True, "not modelled by the surrogate yet (basilisk only)"
            )
        self.params = params
        self.n_envs = n_envs
        self.consts = surrogate.SurrogateConstants.load()
        if array == "auto":
            array = _auto_array(params, self.consts)
        self.array = array
        if array == "jax":
            self._step = _jitted_surrogate_step(params, self.consts)
        elif array == "numpy":
            self._step = functools.partial(
                _surrogate_step, params=params, consts=self.consts, xp=np
            )
        elif array == "numba":
            from opsrl.tasks.leo import surrogate_kernel

            surrogate_kernel.check_supported(params)
            self._step = functools.partial(
                _kernel_surrogate_step, params=params, consts=self.consts
            )
        else:
            raise ValueError(f"array={array!r}: expected 'auto', 'numba', 'jax' or 'numpy'")

    def initial_state(self, ics: Sequence[LEOInitialCondition]) -> Any:
        """The surrogate state of ``ics``; ConfigError for an IC beyond a failure limit."""
        from opsrl.tasks.leo import surrogate

        for ic in ics:  # beyond a failure limit: refused, as on Basilisk
            self.params.check_initial_condition(ic)
        return surrogate.initial_state(ics, self.params, self.consts)

    def step(
        self, state: Any, modes: NDArray[np.int64], noise: NDArray[np.float64], obs_model: str
    ) -> tuple[Any, StepOut]:
        """One decision of all N spacecraft with the selected array backend.

        Returns:
            The new state and its StepOut; the info merges the surrogate's outputs with the summary.
        """
        new, reward, failure, info, summ = self._step(state, modes)
        if self.array == "jax":
            new = type(new)(*(np.asarray(a) for a in new))
            reward, failure = np.asarray(reward), np.asarray(failure)
            info = {k: np.asarray(v) for k, v in info.items()}
        s = LEOSummary(*(np.asarray(a, dtype=float) for a in summ))
        sd = summary_dict(s)
        self._cache = (new, s, sd)  # the environment asks for the summary next
        obs = np.asarray(observe(s, obs_model, self.params, np), dtype=np.float32)
        return new, StepOut(reward, failure, {**info, **sd}, obs)

    def _summary(self, state: Any) -> LEOSummary:
        """Summary of a state (cached for the state the last step returned)."""
        from opsrl.tasks.leo import surrogate

        cache = getattr(self, "_cache", None)
        if cache is not None and cache[0] is state:
            return cast(LEOSummary, cache[1])
        d = surrogate.summary(state, np)
        return LEOSummary(*(np.asarray(d[k], dtype=float) for k in LEOSummary._fields))

    def observe(self, state: Any, obs_model: str) -> NDArray[np.float32]:
        """Observation (N, dim) of ``obs_model`` from the state's summary."""
        return np.asarray(
            observe(self._summary(state), obs_model, self.params, np), dtype=np.float32
        )

    def summary(self, state: Any) -> dict[str, NDArray[Any]]:
        """Plain-data summary of the state.

        For the last stepped state: a copy of the dict cached by :meth:`step` (the same arrays
        as that step's info entries).
        """
        cache = getattr(self, "_cache", None)
        if cache is not None and cache[0] is state:
            return dict(cache[2])
        return summary_dict(self._summary(state))


def _surrogate_step(
    state: Any, modes: Any, params: LEOParams, consts: Any, xp: Any
) -> tuple[Any, ...]:
    """One surrogate decision plus the summary of the new state.

    Jitted as one function; observations are taken outside so a new observation model does
    not recompile.
    """
    from opsrl.tasks.leo import surrogate

    return _with_summary(*surrogate.step(state, modes, params, consts, xp), xp=xp)


def _kernel_surrogate_step(
    state: Any, modes: Any, params: LEOParams, consts: Any
) -> tuple[Any, ...]:
    """_surrogate_step through the compiled kernel."""
    from opsrl.tasks.leo import surrogate_kernel

    return _with_summary(*surrogate_kernel.step(state, modes, params, consts), xp=np)


def _with_summary(new: Any, reward: Any, failure: Any, info: Any, xp: Any) -> tuple[Any, ...]:
    from opsrl.tasks.leo import surrogate

    d = surrogate.summary(new, xp)
    return new, reward, failure, info, LEOSummary(*(d[k] for k in LEOSummary._fields))


def _auto_array(params: LEOParams, consts: Any) -> str:
    """Array backend name: numba if importable and supported, else jax if installed, else numpy."""
    try:
        from opsrl.tasks.leo import surrogate_kernel
    except ImportError:
        pass
    else:
        try:
            surrogate_kernel.check_supported(params)
        except ValueError:
            pass
        else:
            return "numba"
    return "jax" if jax_numpy() is not None else "numpy"


@functools.lru_cache(maxsize=64)
def _jitted_surrogate_step(params: LEOParams, consts: Any) -> Any:
    jnp = jax_numpy()
    if jnp is None:
        raise RuntimeError("array='jax' needs jax installed")
    import jax

    return jax.jit(functools.partial(_surrogate_step, params=params, consts=consts, xp=jnp))


# What the studies need (paper Tables 4-6). compare's budgets: quick, PPO 300k decisions per
# run, GA 150 generations (24 x 540 x 151 = 1.96M decisions), 100 surrogate episodes per agent
# and IC set, 2 Basilisk episodes per agent and IC set (24 in all, ~7 s each); measured on a
# 2-core machine at load average 6-8: 7.9 min (PPO 42 s each, GA 17 s, surrogate evaluations
# 13 s, Basilisk 618 s of process time), idle ~2.5 min; PPO still learns (0.88 on random ICs).
# paper: 1M PPO decisions (Table 3); the GA gets ~10x PPO's interactions (800 x 24 x 540 =
# 10.4M, Fig. 9); 10 Basilisk episodes per agent and IC set (120 episodes, ~7 min on 2 cores).
_CORNERS = ({"mass_kg": 330.0, "load_w": 5.0},
            *({"mass_kg": m, "load_w": w} for m in (200.0, 400.0) for w in (3.0, 7.0)))  # fmt: skip
PRESETS = StudyPresets(
    compare={
        # quick: 5 jax seeds; the GA's 150 generations cost ~40 s a seed here, so 2 seeds (an
        # inter-seed band) fit make demo's 9 minutes; Basilisk: 1 random-IC episode per member
        # (16 members; a Basilisk process costs ~25 s, 2 at a time: both IC sets took 8.7 min)
        "quick": CompareBudget(
            300_000, 150, process_episodes=1, seeds=5, ga_seeds=2, process_demo=False
        ),
        "paper": CompareBudget(1_000_000, 800, process_episodes=4, seeds=10, ga_seeds=3),
    },
    # Table 5: spacecraft mass and electrical load, linear axes, nominal 330 kg and 5 W
    robustness_axes=(
        RobustnessAxis("mass_kg", 200.0, 400.0, False, 330.0),
        RobustnessAxis("load_w", 3.0, 7.0, False, 5.0),
    ),
    # points of the robustness study re-evaluated on Basilisk beside the surrogate
    process_grids={
        "coarse": tuple(
            {"mass_kg": m, "load_w": w} for m in (200.0, 300.0, 400.0) for w in (3.0, 5.0, 7.0)
        ),
        "corners": _CORNERS,
    },
    intrinsic_dim_obs_models=("ldr",),
    # Table 4 (mean over 100 runs), demonstration and random ICs
    paper_table4={
        "heuristic": (0.8500, 0.7372),
        "GA timeline": (0.8700, -0.5576),
        "PPO": (0.8024, 0.7624),
        "shielded PPO": (0.8406, 0.8038),
    },
)


def make_task() -> Task:
    """The LEO attitude and health task (listed in :data:`opsrl.tasks.BUILTIN_TASKS`)."""
    return Task(
        name="leo",
        mode_names=MODE_NAMES,
        observations=OBSERVATIONS,
        failure_reasons=FAILURE_REASONS,
        params_type=LEOParams,
        backends={
            "surrogate": SurrogateBackend,
            "numpy": functools.partial(SurrogateBackend, array="numpy"),
            "jax": functools.partial(SurrogateBackend, array="jax"),
            "numba": functools.partial(SurrogateBackend, array="numba"),
            "basilisk": BasiliskBackend,
        },
        default_backend="surrogate",
        process_backends=frozenset({"basilisk"}),
        safety_model_factory="opsrl.tasks.leo.shield:safety_model",
        env_ids=(
            EnvId("opsrl/LEOHealth-v0", "surrogate"),
            EnvId("opsrl/LEOHealthBasilisk-v0", "basilisk", vector=False),
        ),
        start_states=StartStates(
            "opsrl.tasks.leo:start_state.schema.json",
            "opsrl.tasks.leo.start_state:load",
            "opsrl.tasks.leo.start_state:dump",
        ),
        functional="opsrl.tasks.leo.functional:make_functional",
        presets=PRESETS,
        tools={
            "calibrate": Tool(
                "opsrl.tasks.leo.calibrate:main", "fit the LEO surrogate to Basilisk rollouts"
            ),
            "gap": Tool(
                "opsrl.tasks.leo.gap:main", "measure the surrogate-vs-Basilisk simulation gap"
            ),
        },
    )
