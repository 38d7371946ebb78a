"""Operational and safety limits of a task, read from its safety abstraction (paper Table 1).

A task's :class:`~opsrl.shields.abstraction.Abstraction` orders each observed variable's
values into labelled intervals, and its safety model names the *nominal* states. For each
variable, the thresholds bounding the nominal interval are its **operational limits** and
those bounding a failure interval its **safety limits**. For the LEO task this gives Table 1
exactly: body rate 0.05 rad/s operational (no safety limit), largest wheel speed 1000 rpm
operational and 1500 rpm safety (upper limits), stored charge 5 W h operational and 0 W h safety
(lower limits); stationkeeping: estimated control error 40 / 80 km, position sigma 4 km.

Crossing follows the abstraction's convention (a value exactly on a threshold belongs to the
lower interval): an upper limit t is crossed when v > t, a lower limit when v <= t. The
margin is the signed distance to the limit on the safe side (t - v for an upper limit,
v - t for a lower one), in the variable's unit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from opsrl.tasks.base import Params, Task


@dataclass(frozen=True)
class Limit:
    """One limit of one observed variable.

    Attributes:
        variable: the abstraction's variable name (``wheel``).
        key: the state-summary key it applies to (``wheel_speed_max_rpm``).
        kind: ``operational`` (leaves the nominal interval) or ``safety`` (enters failure).
        side: ``upper`` (values above it cross) or ``lower`` (values at or below it cross).
        value: the threshold, in the key's unit.
    """

    variable: str
    key: str
    kind: Literal["operational", "safety"]
    side: Literal["upper", "lower"]
    value: float

    @property
    def name(self) -> str:
        """A stable id such as ``wheel_speed_max_rpm.safety.upper``."""
        return f"{self.key}.{self.kind}.{self.side}"

    def margin(self, values: Any) -> NDArray[np.float64]:
        """Signed distance to the limit on the safe side (key's unit; < 0 or 0 may cross)."""
        v = np.asarray(values, dtype=float)
        return self.value - v if self.side == "upper" else v - self.value

    def crossed(self, values: Any) -> NDArray[np.bool_]:
        """True where the value is beyond the limit (abstraction convention, module doc)."""
        v = np.asarray(values, dtype=float)
        return v > self.value if self.side == "upper" else v <= self.value

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON)."""
        return {
            "name": self.name,
            "variable": self.variable,
            "key": self.key,
            "kind": self.kind,
            "side": self.side,
            "value": float(self.value),
        }


def task_limits(task: Task, params: Params | None = None) -> list[Limit]:
    """The operational and safety limits of ``task`` (module docstring), in variable order.

    Args:
        task: a task that declares a safety model (``Task.safety_model_factory``).
        params: its parameters, passed to the safety-model factory.

    Returns:
        Limits per variable: operational ones first, then safety ones.

    Raises:
        ConfigError: the task declares no safety model.
    """
    model = task.safety_model(params)
    ab = model.abstraction
    nominal = sorted(model.nominal_states) or [0]
    labels = ab.levels_of(nominal[0])
    out: list[Limit] = []
    for v in ab.variables:
        k = v.labels.index(labels[v.name])  # the nominal interval
        op: list[Limit] = []
        if k > 0:
            op.append(Limit(v.name, v.key, "operational", "lower", float(v.thresholds[k - 1])))
        if k < len(v.thresholds):
            op.append(Limit(v.name, v.key, "operational", "upper", float(v.thresholds[k])))
        fail = [j for j, lab in enumerate(v.labels) if lab in v.failure]
        safety: list[Limit] = []
        below = [j for j in fail if j < k]
        above = [j for j in fail if j > k]
        if below:
            safety.append(Limit(v.name, v.key, "safety", "lower", float(v.thresholds[max(below)])))
        if above:
            t = float(v.thresholds[min(above) - 1])
            safety.append(Limit(v.name, v.key, "safety", "upper", t))
        safety_values = {(s.side, s.value) for s in safety}
        out += [o for o in op if (o.side, o.value) not in safety_values] + safety
    return out
