"""Safety model of the stationkeeping task (paper Sec. IV.A.2, Fig. 7).

Observed variables (on-board knowledge only, never the true error):

* ``ctrl``: estimated control error |x_hat - x*| (position), nominal < 40 km <= high < 80 km
  <= failure. 80 km is the burn's linear limit: beyond it the controller cannot return, so
  the abstraction treats it as failure (conservative: the episode itself fails at 100 km).
* ``cov``: position 1-sigma sqrt(trace P_rr), low < 4 km <= high (about 17 decisions after
  an orbit determination). The covariance model (Eq. 14) does not know J2, so the true
  estimation error grows faster than sigma (measured: 0.4 -> 13 km in 20 decisions, 100 km
  in 95 while sigma reached 9 km); a high sigma therefore means "the truth may be anywhere".

Transitions (expert knowledge):

* science: the control error drifts (nominal -> nominal/high, high -> high/failure); the
  covariance grows (low -> low/high); with a high covariance the unseen true error may
  already be beyond the limit (any label, including failure);
* orbit determination: the covariance collapses to low; the estimate moves to the truth, by
  little when the covariance was low (the drift continues: nominal -> nominal/high,
  high -> high/failure), while with a high covariance a high estimated error may prove
  smaller than believed (high -> nominal/high);
* orbit control: a burn within the linear limit returns the estimated error to nominal; with
  a high covariance it steers on a poor estimate and may leave the true error beyond the
  limit (-> nominal/failure).

Hence Fig. 7's rules: near the limit with a low covariance only the burn is safe; with both
high, estimation comes first. The safe loop (estimate, burn, observe) is what makes the
winning region non-empty for the infinite-horizon ``G !fail``.
"""

from __future__ import annotations

from collections.abc import Mapping

from opsrl.shields.abstraction import Abstraction, Variable
from opsrl.shields.synthesis import SafetyModel
from opsrl.tasks.stationkeep.dynamics import ORBIT_CONTROL, ORBIT_DETERMINATION, SCIENCE
from opsrl.tasks.stationkeep.params import StationkeepParams

CTRL = Variable(
    "ctrl", "control_error_km", (40.0, 80.0), ("nominal", "high", "failure"), frozenset({"failure"})
)
COV = Variable("cov", "sigma_pos_km", (4.0,), ("low", "high"))
ABSTRACTION = Abstraction((CTRL, COV))


def next_labels(var: str, cur: Mapping[str, str], mode: int) -> set[str]:
    """Possible labels of variable ``var`` after one decision in ``mode`` (the module's rules).

    Args:
        var: the variable's name.
        cur: current label of every variable, by name.
        mode: the decision's mode index.

    Returns:
        The labels ``var`` may take next (the safety MDP's support, paper Eq. 8).
    """
    c, p = cur["ctrl"], cur["cov"]
    if var == "cov":
        return (
            {"low"}
            if mode == ORBIT_DETERMINATION
            else ({"low", "high"} if p == "low" else {"high"})
        )
    if mode == SCIENCE:
        if p == "high":
            return {"nominal", "high", "failure"}
        return {"nominal", "high"} if c == "nominal" else {"high", "failure"}
    if mode == ORBIT_DETERMINATION:
        if c == "nominal" or p == "high":
            return {"nominal", "high"}
        return {"high", "failure"}
    assert mode == ORBIT_CONTROL
    return {"nominal", "failure"} if p == "high" else {"nominal"}


COV_TIMER = Variable(
    "cov", "sigma_pos_km", (0.8, 1.5, 2.5, 4.0), ("od0", "od1", "od2", "od3", "high")
)
"""The ``od_timer`` variant's covariance: at nominal Q (Eq. 14) sigma is a clock since the last
orbit determination: 0.39 km right after it (od0), 1.0-1.4 km 1-2 decisions later (od1),
1.7-2.4 km at 3-6 (od2), 2.6-3.9 km at 7-16 (od3), >= 4 km from 17 on (high)."""
ABSTRACTION_TIMER = Abstraction((CTRL, COV_TIMER))
ABSTRACTIONS = {"default": ABSTRACTION, "od_timer": ABSTRACTION_TIMER}
"""Abstractions a stationkeeping shield may use (``opsrl shield synth --abstraction``)."""


def next_labels_timer(var: str, cur: Mapping[str, str], mode: int) -> set[str]:
    """Declared support of the ``od_timer`` abstraction.

    Fig. 7's rules with the covariance split by time since the last orbit determination.
    Without one, sigma may stay in its bin or grow into any higher one (faster under a larger
    Q); the control error follows the default rules with ``cov=high`` as the high covariance
    and the od bins as low.
    """
    order = COV_TIMER.labels
    p = cur["cov"]
    if var == "cov":
        return {"od0"} if mode == ORBIT_DETERMINATION else set(order[order.index(p) :])
    return next_labels(var, {"ctrl": cur["ctrl"], "cov": "high" if p == "high" else "low"}, mode)


def safety_model(
    params: StationkeepParams | None = None, abstraction: str = "default"
) -> SafetyModel:
    """The stationkeeping safety model: ``ctrl`` x ``cov`` abstraction, Fig. 7's transitions.

    ``params`` is unused: the thresholds are fixed (module docstring). Nominal state: ctrl
    nominal with low covariance; reward mode: science. ``abstraction="od_timer"`` splits the
    covariance by time since the last orbit determination (an option for robust shields; the
    default shield and its numbers are unchanged).
    """
    if abstraction not in ABSTRACTIONS:
        raise ValueError(f"abstraction {abstraction!r}: choose one of {sorted(ABSTRACTIONS)}")
    ab = ABSTRACTIONS[abstraction]
    low = "low" if abstraction == "default" else "od0"
    nominal = frozenset({ab.state_index(ctrl="nominal", cov=low)})
    return SafetyModel(
        ab,
        ("science", "orbit_determination", "orbit_control"),
        next_labels if abstraction == "default" else next_labels_timer,
        nominal_states=nominal,
        reward_mode=SCIENCE,
    )
