"""A tiny third-party task, defined only here: a battery-powered science toy.

It is what README's "Add your own task" walks through, and the conformance suite runs on it
exactly as on the built-in tasks (no file under ``src/`` names it).

One spacecraft per row; each decision it either does science (mode 0), which pays only when a
target is in view and always drains the battery, or charges (mode 1). Whether a target is in
view at the next decision is a fair coin (one standard normal per step). The battery empties
(failure) below 0 Wh.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np

from opsrl.shields.abstraction import Abstraction, Variable
from opsrl.shields.synthesis import SafetyModel
from opsrl.tasks.base import EnvId, Params, StepOut, Task
from opsrl.tasks.observation import Feature, ObservationModels, Quantity, Readout

SCIENCE, CHARGE = 0, 1


# -- 1. parameters: a frozen dataclass, SI-style units in the names ------------------------
@dataclass(frozen=True)
class BatteryParams(Params):
    """Constants of the toy (Wh per decision)."""

    battery_capacity_wh: float = 10.0
    science_cost_wh: float = 2.0
    charge_rate_wh: float = 3.0
    n_decisions: int = 50
    demo_charge_wh: float = 5.0
    ic: Literal["demo", "random"] = "random"

    _positive: ClassVar[tuple[str, ...]] = ("battery_capacity_wh", "n_decisions")
    _non_negative: ClassVar[tuple[str, ...]] = ("science_cost_wh", "charge_rate_wh")

    def demonstration_ic(self) -> tuple[float, float]:
        """(stored charge Wh, target in view) of the fixed demonstration start."""
        return (self.demo_charge_wh, 1.0)

    def sample(self, rng: np.random.Generator) -> tuple[float, float]:
        if self.ic == "demo":
            return self.demonstration_ic()
        return (rng.uniform(2.0, self.battery_capacity_wh), float(rng.integers(2)))


# -- 2. a batched backend: state is a NamedTuple of (N,) arrays ----------------------------
class BatteryState(NamedTuple):
    stored_charge_wh: Any
    target: Any  # 1.0: a science target is in view during the next decision


class BatteryBackend:
    def __init__(self, params: BatteryParams, n_envs: int) -> None:
        self.params = params

    def initial_state(self, ics: Sequence[tuple[float, float]]) -> BatteryState:
        return BatteryState(*(np.array(col, dtype=float) for col in zip(*ics, strict=True)))

    def step(
        self, state: BatteryState, modes: Any, noise: Any, obs_model: str
    ) -> tuple[BatteryState, StepOut]:
        p = self.params
        science = modes == SCIENCE
        charge = np.where(
            science,
            state.stored_charge_wh - p.science_cost_wh,
            np.minimum(state.stored_charge_wh + p.charge_rate_wh, p.battery_capacity_wh),
        )
        failure = np.where(charge <= 0.0, 1, 0)
        pay = np.where(state.target > 0.5, 1.0, -1.0) / p.n_decisions
        reward = np.where(failure > 0, -1.0, np.where(science, pay, 0.0))
        new = BatteryState(charge, (noise[:, 0] > 0.0).astype(float))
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


# -- 5. the Task: everything the tools need ------------------------------------------------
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
    )


def make_plugin_task() -> Task:
    """The same toy under the name its test entry point registers (``battery_plugin``)."""
    return make_task("battery_plugin")
