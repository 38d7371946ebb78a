"""Start-state files of the stationkeeping task (``opsrl plan --start FILE``; ``opsrl-start/1``).

A flight team gives the reference orbit state, the true state error (truth minus reference,
Eq. 10's e_s as a 6-vector), the estimation error (truth minus estimate) and the position
variance of the estimate (which sets ``p0_pos_km2``, Eq. 14's initial covariance). All in
km and km/s, Mars-centred inertial.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from opsrl.tasks.base import ConfigError
from opsrl.tasks.stationkeep.params import StationkeepIC, StationkeepParams

SCHEMA = "opsrl-start/1"


def load(doc: dict[str, Any], params: StationkeepParams) -> tuple[StationkeepParams, StationkeepIC]:
    """Parameters (``p0_pos_km2`` replaced when given) and the initial condition of a document.

    Args:
        doc: the start-state document (already validated against the schema).
        params: the task parameters the procedure runs with.

    Returns:
        ``(params, StationkeepIC)``; the truth is ``reference + state_error`` and the estimate
        ``truth - estimation_error``.

    Raises:
        ConfigError: the reference orbit is inside Mars (naming the field).
    """
    x_ref = np.asarray(doc["reference_rv"], dtype=float)
    r = float(np.linalg.norm(x_ref[:3]))
    if not math.isfinite(r) or r <= params.radius_km:
        raise ConfigError("reference_rv", doc["reference_rv"], "position must be outside Mars")
    x_true = x_ref + np.asarray(doc["state_error"], dtype=float)
    x_est = x_true - np.asarray(doc["estimation_error"], dtype=float)
    if "position_variance_km2" in doc:
        params = params.replace(p0_pos_km2=float(doc["position_variance_km2"]))
    return params, StationkeepIC(x_true, x_ref, x_est)


def dump(ic: StationkeepIC, params: StationkeepParams) -> dict[str, Any]:
    """The start-state document of ``ic`` (inverse of :func:`load` to rounding)."""
    x_true, x_ref, x_est = (np.asarray(x, dtype=float) for x in (ic.x_true, ic.x_ref, ic.x_est))
    return {
        "schema": SCHEMA,
        "task": "stationkeep",
        "reference_rv": x_ref.tolist(),
        "state_error": (x_true - x_ref).tolist(),
        "estimation_error": (x_true - x_est).tolist(),
        "position_variance_km2": float(params.p0_pos_km2),
    }
