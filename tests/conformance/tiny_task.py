"""A tiny third-party task, defined only here: a battery-powered science toy.

It is what README's "Add your own task" walks through, and the conformance suite runs on it
exactly as on the built-in tasks (no file under ``src/`` names it).

One spacecraft per row; each decision it either does science (mode 0), which pays only when a
target is in view and always drains the battery, or charges (mode 1). Whether a target is in
view at the next decision is a fair coin (one standard normal per step). The battery empties
(failure) below 0 Wh.

Its step is one pure function over the array namespace (``xp``: numpy for the Gymnasium
backend, jax.numpy for the jitted trainer), so it also declares a functional form
(``--trainer jax``) and the budgets of the studies (``opsrl compare``, robustness).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np

from opsrl.shields.abstraction import Abstraction, Variable
from opsrl.shields.synthesis import SafetyModel
from opsrl.tasks.base import (
    CompareBudget,
    EnvId,
    FunctionalEnv,
    Params,
    RobustnessAxis,
    StartStates,
    StepOut,
    StudyPresets,
    Task,
)
from opsrl.tasks.observation import Feature, ObservationModels, Quantity, Readout
from opsrl.xp import jax_numpy

SCIENCE, CHARGE = 0, 1


# -- 1. parameters: a frozen dataclass, SI-style units in the names ------------------------
@dataclass(frozen=True)
class BatteryParams(Params):
    """Constants of the toy (Wh per decision)."""

    battery_capacity_wh: float = 10.0
    science_cost_wh: float = 2.0
    charge_rate_wh: float = 3.0
    n_decisions: int = 50
    decision_dt_s: float = 60.0  # procedures (opsrl plan) time their decisions with it
    demo_charge_wh: float = 5.0
    min_start_charge_wh: float = 2.0  # random starts: charge ~ U(this, capacity)
    ic: Literal["demo", "random"] = "random"

    _positive: ClassVar[tuple[str, ...]] = ("battery_capacity_wh", "n_decisions")
    _non_negative: ClassVar[tuple[str, ...]] = ("science_cost_wh", "charge_rate_wh")

    def demonstration_ic(self) -> tuple[float, float]:
        """(stored charge Wh, target in view) of the fixed demonstration start."""
        return (self.demo_charge_wh, 1.0)

    def sample(self, rng: np.random.Generator) -> tuple[float, float]:
        if self.ic == "demo":
            return self.demonstration_ic()
        return (
            rng.uniform(self.min_start_charge_wh, self.battery_capacity_wh),
            float(rng.integers(2)),
        )


# -- 2. a batched backend: state is a NamedTuple of (N,) arrays ----------------------------
class BatteryState(NamedTuple):
    stored_charge_wh: Any
    target: Any  # 1.0: a science target is in view during the next decision


def battery_step(
    state: BatteryState, modes: Any, noise: Any, p: BatteryParams, xp: Any
) -> tuple[BatteryState, Any, Any]:
    """One decision of every spacecraft: (new state, reward, failure code), pure in ``xp``."""
    science = modes == SCIENCE
    charge = xp.where(
        science,
        state.stored_charge_wh - p.science_cost_wh,
        xp.minimum(state.stored_charge_wh + p.charge_rate_wh, p.battery_capacity_wh),
    )
    failure = xp.where(charge <= 0.0, 1, 0)
    pay = xp.where(state.target > 0.5, 1.0, -1.0) / p.n_decisions
    reward = xp.where(failure > 0, -1.0, xp.where(science, pay, 0.0))
    return BatteryState(charge, (noise[:, 0] > 0.0).astype(float)), reward, failure


class BatteryBackend:
    def __init__(self, params: BatteryParams, n_envs: int) -> None:
        self.params = params

    def initial_state(self, ics: Sequence[tuple[float, float]]) -> BatteryState:
        return BatteryState(*(np.array(col, dtype=float) for col in zip(*ics, strict=True)))

    def step(
        self, state: BatteryState, modes: Any, noise: Any, obs_model: str
    ) -> tuple[BatteryState, StepOut]:
        new, reward, failure = battery_step(state, modes, noise, self.params, np)
        return new, StepOut(reward, failure, {}, self.observe(new, obs_model))

    def observe(self, state: BatteryState, obs_model: str) -> Any:
        return OBSERVATIONS.observe(state._asdict(), obs_model, self.params).astype(np.float32)

    def summary(self, state: BatteryState) -> dict[str, Any]:
        return {"stored_charge_wh": state.stored_charge_wh, "target": state.target}


# -- 3. observation models as data: features of the summary, with their scales -------------
OBSERVATIONS = ObservationModels(
    quantities=(Quantity("stored_charge_wh", unit="Wh"), Quantity("target")),
    models={
        # "ldr" is the model every command uses unless told otherwise
        "ldr": (Feature("stored_charge_wh", scale="battery_capacity_wh"), Feature("target")),
        "charge": (Feature("stored_charge_wh", scale="battery_capacity_wh"),),
    },
    readouts=(Readout("stored_charge_wh", "stored_charge_wh"),),
)


# -- 4. the safety model: an abstraction and per-mode label transitions ---------------------
CHARGE_V = Variable(
    "charge", "stored_charge_wh", (0.0, 2.0), ("failure", "low", "nominal"), frozenset({"failure"})
)


def next_labels(var: str, cur: Mapping[str, str], mode: int) -> set[str]:
    if mode == CHARGE:
        return {"nominal"}  # +3 Wh from anything above 0 Wh is above 2 Wh
    return {"low", "nominal"} if cur["charge"] == "nominal" else {"failure", "low"}


def safety_model(params: BatteryParams | None = None) -> SafetyModel:
    ab = Abstraction((CHARGE_V,))
    return SafetyModel(
        ab,
        ("science", "charge"),
        next_labels,
        nominal_states=frozenset({ab.state_index(charge="nominal")}),
        reward_mode=SCIENCE,
    )


# -- 5. the functional form: the same step as jax functions, for ``--trainer jax`` ---------
def functional(
    params: BatteryParams, obs_model: str, backend: str | None, seed: int, ic_pool: int
) -> FunctionalEnv:
    import jax

    jnp = jax_numpy()

    def observe(s: BatteryState) -> Any:
        return OBSERVATIONS.observe(s._asdict(), obs_model, params, jnp).astype(jnp.float32)

    def sample(key: Any, n: int) -> tuple[BatteryState, Any]:  # as BatteryParams.sample
        if params.ic == "demo":
            s = BatteryState(*(jnp.full(n, v) for v in params.demonstration_ic()))
        else:
            kc, kt = jax.random.split(key)
            lo, hi = params.min_start_charge_wh, params.battery_capacity_wh
            charge = jax.random.uniform(kc, (n,), jnp.float64, lo, hi)
            s = BatteryState(charge, jax.random.bernoulli(kt, 0.5, (n,)).astype(float))
        return s, observe(s)

    def noise(key: Any, n: int) -> Any:
        return jax.random.normal(key, (n, 1), jnp.float64)

    def step(s: BatteryState, modes: Any, nz: Any) -> tuple[BatteryState, Any, Any, Any]:
        new, reward, failure = battery_step(s, modes, nz, params, jnp)
        return new, observe(new), reward, failure

    def summary(s: BatteryState) -> dict[str, Any]:
        return {"stored_charge_wh": s.stored_charge_wh, "target": s.target}

    dim = OBSERVATIONS.dims[obs_model]
    return FunctionalEnv(dim, params.n_decisions, sample, noise, step, summary)


# -- 6. what the studies need: compare budgets, the robustness grid (two axes) -------------
PRESETS = StudyPresets(
    compare={"quick": CompareBudget(ppo_timesteps=2048, ga_generations=2, episodes=10, seeds=2)},
    robustness_axes=(
        RobustnessAxis("science_cost_wh", 1.0, 3.0, log=False, nominal=2.0),
        RobustnessAxis("charge_rate_wh", 2.0, 4.0, log=False, nominal=3.0),
    ),
)


# -- 7. a start-state file format (``opsrl plan --start FILE``), as JSON Schema and functions
def load_start(doc: dict[str, Any], params: BatteryParams) -> tuple[BatteryParams, Any]:
    return params, (float(doc["stored_charge_wh"]), float(doc["target"]))


def dump_start(ic: tuple[float, float], params: BatteryParams) -> dict[str, Any]:
    return {"schema": "opsrl-start/1", "task": "battery", "stored_charge_wh": float(ic[0]),
            "target": float(ic[1])}  # fmt: skip


# -- 8. the Task: everything the tools need ------------------------------------------------
def make_task(name: str = "battery") -> Task:
    return Task(
        name=name,
        mode_names=("science", "charge"),
        observations=OBSERVATIONS,
        failure_reasons=("none", "battery_empty"),
        params_type=BatteryParams,
        backends={"numpy": BatteryBackend},
        default_backend="numpy",
        noise_dim=1,
        noise_modes=frozenset({SCIENCE, CHARGE}),
        safety_model_factory=safety_model,
        env_ids=(EnvId(f"opsrl-test/{name.capitalize()}-v0"),),
        functional=functional,
        presets=PRESETS,
        start_states=StartStates(
            "tests.conformance:battery_start.schema.json",
            "tests.conformance.tiny_task:load_start",
            "tests.conformance.tiny_task:dump_start",
        ),
    )


def make_plugin_task() -> Task:
    """The same toy under the name its test entry point registers (``battery_plugin``)."""
    return make_task("battery_plugin")
