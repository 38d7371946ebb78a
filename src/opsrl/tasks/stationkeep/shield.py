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

Robust variants (``opsrl shield synth --robust ... --abstraction NAME``): ``od_timer`` splits
the covariance into a clock that only holds at nominal Q; ``od_clock`` reads the on-board fix
clock (decisions since the last converged orbit determination, and that fix's sigma), which
bounds the hidden estimation error for every J2 and Q of Table 5's range, so the fixed
OD-burn-science cycle is a winning strategy there (README, "Robust shields").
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


CTRL_CLOCK = Variable(
    "ctrl",
    "control_error_km",
    (10.0, 40.0, 80.0),
    ("small", "nominal", "high", "failure"),
    frozenset({"failure"}),
)
"""The ``od_clock`` variant's control error: the default bins with ``small`` (< 10 km) split off
``nominal``: what a burn leaves (Eq. 13 settles in ~100 s, e_c ~ 0 after a decision) and what
an orbit determination reveals after a fresh fix (the true error then is mostly the J2 drift
since it: 0.3 km at nominal J2, 24 km at 100x J2 for an OD taken two decisions after it)."""
CLOCK = Variable(
    "clock", "decisions_since_fix", (0.0, 1.0, 2.0, 3.0), ("t0", "t1", "t2", "t3", "stale")
)
"""The ``od_clock`` variant's clock: decisions since the estimate was last fixed (a converged
orbit determination, or the episode start), counted on board (``BatchState.od_age``)."""
FIX = Variable("fix", "fix_sigma_pos_km", (4.0,), ("od", "coarse"))
"""The ``od_clock`` variant's fix quality: position 1-sigma of the estimate at that fix, 0.39 km
after an orbit determination (P+, Eq. 15), 17.3 km for the initial estimate (P0)."""
ABSTRACTION_CLOCK = Abstraction((CTRL_CLOCK, CLOCK, FIX))
ABSTRACTIONS = {
    "default": ABSTRACTION,
    "od_timer": ABSTRACTION_TIMER,
    "od_clock": ABSTRACTION_CLOCK,
}
"""Abstractions a stationkeeping shield may use (``opsrl shield synth --abstraction``)."""


def next_labels_clock(var: str, cur: Mapping[str, str], mode: int) -> set[str]:
    """Declared support of the ``od_clock`` abstraction (expert rules).

    The robust synthesis adds every simulated transition to them. A fix is *fresh* when it
    came from an orbit determination at most two decisions ago: the hidden estimation error
    is then the J2 drift since it (at 100x J2 from the demonstration IC 2.7, 10.7, 24, 44 km
    one to four decisions after it, growing ~ t^2; 100x less at nominal J2). The clock
    advances one bin per decision (``stale`` absorbs); an orbit determination resets it to
    ``t0`` with an ``od`` fix when it converges: always from a fresh fix, or from the initial
    estimate (error N(0, P0), 17 km 1-sigma, inside the filter's 50 km linear limit); from an
    older fix the clock may advance instead.

    The control error, from a fresh fix: science drifts it one bin up at most; orbit
    determination replaces it by the true error (the estimate's plus the drift: one bin up at
    most, possibly lower); a burn leaves it ``small``. From the initial estimate, orbit
    determination reveals any non-failure value (the task's initial conditions keep the truth
    within 75 km of the reference, :meth:`.StationkeepParams.sample`). Otherwise the hidden
    error is unbounded: every mode may end in failure (a burn still leaves the estimated
    error ``small``).
    """
    clocks, ctrls = CLOCK.labels, CTRL_CLOCK.labels
    k = clocks.index(cur["clock"])
    later = clocks[min(k + 1, len(clocks) - 1)]
    od = mode == ORBIT_DETERMINATION
    fresh = cur["fix"] == "od" and cur["clock"] in ("t0", "t1", "t2")
    initial = cur["fix"] == "coarse" and cur["clock"] == "t0"
    converges = fresh or initial
    if var == "clock":
        return ({"t0"} if converges else {"t0", later}) if od else {later}
    if var == "fix":
        return ({"od"} if converges else {"od", cur["fix"]}) if od else {cur["fix"]}
    c = ctrls.index(cur["ctrl"])
    if mode == ORBIT_CONTROL:
        return {"small"} if fresh else {"small", "failure"}
    if od and initial:
        return set(ctrls[:3])
    if not fresh:
        return set(ctrls)
    up = set(ctrls[c : c + 2])
    return up if mode == SCIENCE else up | {ctrls[max(c - 1, 0)]}


def safety_model(
    params: StationkeepParams | None = None, abstraction: str = "default"
) -> SafetyModel:
    """The stationkeeping safety model: ``ctrl`` x ``cov`` abstraction, Fig. 7's transitions.

    ``params`` is unused: the thresholds are fixed (module docstring). Nominal state: ctrl
    nominal with low covariance; reward mode: science. ``abstraction="od_timer"`` splits the
    covariance by time since the last orbit determination; ``abstraction="od_clock"`` is
    ``ctrl`` (with a ``small`` bin) x the fix clock x the fix's quality, nominal states the
    fresh-fix states with a small or nominal error (options for robust shields; the default
    shield and its numbers are unchanged).
    """
    if abstraction not in ABSTRACTIONS:
        raise ValueError(f"abstraction {abstraction!r}: choose one of {sorted(ABSTRACTIONS)}")
    ab = ABSTRACTIONS[abstraction]
    if abstraction == "od_clock":
        nominal = frozenset(
            ab.state_index(ctrl=c, clock=t, fix="od")
            for c in ("small", "nominal")
            for t in ("t0", "t1", "t2")
        )
        rules = next_labels_clock
    else:
        low = "low" if abstraction == "default" else "od0"
        nominal = frozenset({ab.state_index(ctrl="nominal", cov=low)})
        rules = next_labels if abstraction == "default" else next_labels_timer
    return SafetyModel(
        ab,
        ("science", "orbit_determination", "orbit_control"),
        rules,
        nominal_states=nominal,
        reward_mode=SCIENCE,
    )
