"""Start-state files of the LEO task (``opsrl plan --start FILE``; schema ``opsrl-start/1``).

A flight team writes the spacecraft's state at the start of a procedure: the epoch (UTC), the
classical orbit elements, the attitude (MRP sigma_BN), the body rate, the wheel speeds and the
battery charge. :func:`load` turns a document that passed ``start_state.schema.json`` into
the task parameters it implies (``epoch_utc``) and one :class:`LEOInitialCondition`; the
checks the schema cannot express (|sigma| <= 1, the failure limits of
:meth:`LEOParams.check_initial_condition`) raise :class:`ConfigError` naming the field.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Any

from opsrl.tasks.base import ConfigError
from opsrl.tasks.leo.params import LEOInitialCondition, LEOParams

SCHEMA = "opsrl-start/1"
_ORBIT = ("sma_km", "ecc", "inc_deg", "raan_deg", "argp_deg", "true_anomaly_deg")


def load(doc: dict[str, Any], params: LEOParams) -> tuple[LEOParams, LEOInitialCondition]:
    """Parameters (epoch replaced) and the initial condition of a schema-valid document.

    Args:
        doc: the start-state document (already validated against the schema).
        params: the task parameters the procedure runs with.

    Returns:
        ``(params with epoch_utc = doc["epoch_utc"], initial condition)``.

    Raises:
        ConfigError: the epoch does not parse, |attitude_mrp| > 1, or the state starts
            beyond a failure limit (naming the field).
    """
    epoch = str(doc["epoch_utc"]).removesuffix("Z")
    try:
        datetime.fromisoformat(epoch)
    except ValueError as e:
        raise ConfigError("epoch_utc", doc["epoch_utc"], f"not an ISO 8601 time: {e}") from e
    sigma = tuple(float(x) for x in doc.get("attitude_mrp", (0.0, 0.0, 0.0)))
    if math.sqrt(sum(x * x for x in sigma)) > 1.0 + 1e-12:
        raise ConfigError("attitude_mrp", list(sigma), "|sigma| must be <= 1 (short rotation)")
    orbit = doc["orbit"]
    ic = LEOInitialCondition(
        **{k: float(orbit[k]) for k in _ORBIT},
        wheel_speed_rpm=_vec3(doc["wheel_speed_rpm"]),
        stored_charge_wh=float(doc["stored_charge_wh"]),
        sigma_bn=_vec3(sigma),
        omega_bn_rad_s=_vec3(doc.get("body_rate_rad_s", (0.0, 0.0, 0.0))),
    )
    out = params.replace(epoch_utc=epoch)
    if ic.sma_km * (1.0 - ic.ecc) <= out.earth_radius_km:
        raise ConfigError("orbit.sma_km", ic.sma_km, "perigee would be inside the Earth")
    out.check_initial_condition(ic)
    return out, ic


def dump(ic: LEOInitialCondition, params: LEOParams) -> dict[str, Any]:
    """The start-state document of ``ic`` at ``params.epoch_utc`` (inverse of :func:`load`)."""
    return {
        "schema": SCHEMA,
        "task": "leo",
        "epoch_utc": params.epoch_utc,
        "orbit": {k: float(getattr(ic, k)) for k in _ORBIT},
        "attitude_mrp": [float(x) for x in ic.sigma_bn],
        "body_rate_rad_s": [float(x) for x in ic.omega_bn_rad_s],
        "wheel_speed_rpm": [float(x) for x in ic.wheel_speed_rpm],
        "stored_charge_wh": float(ic.stored_charge_wh),
    }


def _vec3(v: Any) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in v)
    return (a, b, c)
