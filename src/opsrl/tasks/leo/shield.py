"""Safety model of the LEO attitude and health task (paper Sec. IV.B.2, Table 1, Fig. 6).

Variables and thresholds are Table 1's: body rate |omega_BN| nominal <= 0.05 rad/s < high;
largest wheel speed nominal <= 1000 rpm < alert <= 1500 rpm < failure (the safety limit of the
abstraction, half the 3000 rpm at which the simulation fails: a conservative margin); stored
charge failure <= 0 Wh < low <= 5 Wh < nominal. The 2 x 2 x 2 safe combinations are the
paper's q0..q7 plus the lumped ``fail`` (q8), including the "tumble" states (rate high).

Transitions (expert knowledge, Fig. 6 and Sec. IV.B.2):

* body rate: nadir and sun pointing damp it (high -> nominal or still high under science,
  high -> nominal under sun pointing, which "recovers" a tumble); desaturation leaves the
  rate label as it was (a body near rest stays so, a tumbling body keeps tumbling);
* wheels: disturbances build momentum in every mode (nominal -> nominal/alert,
  alert -> alert/failure; slews move momentum between hub and wheels, so an alert may also
  clear: alert -> nominal, seen in simulated transitions by ``opsrl shield synth
  --estimate``); desaturation at low rate removes it (alert -> nominal/alert,
  nominal -> nominal); desaturation while tumbling computes the dump for a body at rest and
  may *increase* it (any label, including failure);
* charge: science (nadir) may drain (nominal -> nominal/low, low -> low/failure); sun
  pointing (charge and desaturation share the reference) recharges in sunlight
  (low -> low/nominal) and drains slowly in eclipse (nominal -> nominal/low).
"""

from __future__ import annotations

from collections.abc import Mapping

from opsrl.shields.abstraction import Abstraction, Variable
from opsrl.shields.synthesis import SafetyModel
from opsrl.tasks.leo.params import MODE_NAMES, LEOParams

SCIENCE, CHARGE, DESAT = 0, 1, 2
RATE = Variable("rate", "omega_BN_norm_rad_s", (0.05,), ("nominal", "high"))
WHEEL = Variable(
    "wheel",
    "wheel_speed_max_rpm",
    (1000.0, 1500.0),
    ("nominal", "alert", "failure"),
    frozenset({"failure"}),
)
CHARGE_V = Variable(
    "charge", "stored_charge_wh", (0.0, 5.0), ("failure", "low", "nominal"), frozenset({"failure"})
)
ABSTRACTION = Abstraction((RATE, WHEEL, CHARGE_V))


def next_labels(var: str, cur: Mapping[str, str], mode: int) -> set[str]:
    """Possible labels of variable ``var`` after one decision in ``mode`` (the module's rules).

    Args:
        var: the variable's name.
        cur: current label of every variable, by name.
        mode: the decision's mode index.

    Returns:
        The labels ``var`` may take next (the safety MDP's support, paper Eq. 8).
    """
    r, w, c = cur["rate"], cur["wheel"], cur["charge"]
    if var == "rate":
        if mode == DESAT:
            return {r}
        if mode == CHARGE:
            return {"nominal"}
        return {"nominal", "high"} if r == "high" else {"nominal"}
    if var == "wheel":
        if mode == DESAT:
            if r == "high":
                return {"nominal", "alert", "failure"}
            return {"nominal"} if w == "nominal" else {"nominal", "alert"}
        # momentum moves between hub and wheels in slews, so an alert can also clear itself
        return {"nominal", "alert"} if w == "nominal" else {"nominal", "alert", "failure"}
    # charge
    if mode == SCIENCE:
        return {"nominal", "low"} if c == "nominal" else {"low", "failure"}
    return {"nominal", "low"}


def safety_model(params: LEOParams | None = None) -> SafetyModel:
    """The LEO safety model: Table 1's abstraction, Fig. 6's transitions.

    ``params`` is unused: the thresholds are the paper's. Nominal state: all three variables
    nominal; reward mode: science.
    """
    nominal = frozenset(
        {ABSTRACTION.state_index(rate="nominal", wheel="nominal", charge="nominal")}
    )
    return SafetyModel(
        ABSTRACTION, MODE_NAMES, next_labels, nominal_states=nominal, reward_mode=SCIENCE
    )
