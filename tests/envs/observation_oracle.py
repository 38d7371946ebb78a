"""Test oracle: the hand-written observation functions and their inverses as they were before
observation models became declared data (opsrl.tasks.observation), copied verbatim.

The declared models must reproduce these bit for bit (float32 observations): identical
observations keep every trained result (README's PPO 0.5162 / 0.5201) reproducible.
"""

from __future__ import annotations

from typing import Any

import numpy as np

RATE_SCALE_RAD_S = 0.05


def stationkeep_observe(state: Any, obs_model: str, p: Any, xp: Any) -> Any:
    n = p.mean_motion_rad_s
    length = p.obs_length_km
    scale = xp.asarray([length] * 3 + [n * length] * 3)
    sigma = xp.sqrt(state.p_diag) / scale
    if obs_model == "full":
        a = p.ref_sma_km
        s = xp.asarray([a] * 3 + [a * n] * 3)
        return xp.concatenate([state.x_est / s, state.x_ref / s, sigma], axis=-1)
    err = (state.x_est - state.x_ref) / scale
    if obs_model == "error_vector":
        return xp.concatenate([err, sigma], axis=-1)
    if obs_model == "ldr":
        return xp.stack(
            [
                xp.sqrt(xp.sum(err[:, :3] ** 2, -1)),
                xp.sqrt(xp.sum(err[:, 3:] ** 2, -1)),
                xp.sqrt(xp.sum(sigma[:, :3] ** 2, -1)),
                xp.sqrt(xp.sum(sigma[:, 3:] ** 2, -1)),
            ],
            axis=-1,
        )
    raise ValueError(f"obs_model={obs_model!r}: expected 'full', 'error_vector' or 'ldr'")


def stationkeep_obs_summary(obs: Any, obs_model: str, params: Any) -> dict[str, Any]:
    obs = np.asarray(obs, dtype=float)
    length = params.obs_length_km
    if obs_model == "ldr":
        return {"control_error_km": obs[:, 0] * length, "sigma_pos_km": obs[:, 2] * length}
    if obs_model == "error_vector":
        return {
            "control_error_km": np.linalg.norm(obs[:, :3], axis=1) * length,
            "sigma_pos_km": np.linalg.norm(obs[:, 6:9], axis=1) * length,
        }
    if obs_model == "full":
        a = params.ref_sma_km
        return {
            "control_error_km": np.linalg.norm(obs[:, :3] - obs[:, 6:9], axis=1) * a,
            "sigma_pos_km": np.linalg.norm(obs[:, 12:15], axis=1) * length,
        }
    raise ValueError(f"obs_model={obs_model!r}")


def leo_observe(s: Any, obs_model: str, p: Any, xp: Any) -> Any:
    wheels = s.wheel_speed_rpm / p.wheel_speed_limit_rpm
    charge = s.stored_charge_wh / p.battery_capacity_wh
    rate = s.omega_BN_rad_s / RATE_SCALE_RAD_S
    if obs_model == "full":
        return xp.concatenate(
            [s.sigma_BR_nadir, s.sigma_BN, rate, wheels, charge[:, None]], axis=-1
        )
    if obs_model == "ldr":
        return xp.stack(
            [
                xp.sqrt(xp.sum(s.sigma_BR_nadir**2, axis=-1)),
                xp.sqrt(xp.sum(rate**2, axis=-1)),
                xp.max(xp.abs(wheels), axis=-1),
                charge,
                s.eclipse,
            ],
            axis=-1,
        )
    raise ValueError(f"obs_model={obs_model!r}: expected 'full' or 'ldr'")


def leo_obs_summary(obs: Any, obs_model: str, params: Any) -> dict[str, Any]:
    obs = np.asarray(obs, dtype=float)
    if obs_model == "ldr":
        rate, wheel, charge = obs[:, 1], obs[:, 2], obs[:, 3]
    elif obs_model == "full":
        rate = np.linalg.norm(obs[:, 6:9], axis=1)
        wheel = np.max(np.abs(obs[:, 9:12]), axis=1)
        charge = obs[:, 12]
    else:
        raise ValueError(f"obs_model={obs_model!r}")
    return {
        "omega_BN_norm_rad_s": rate * RATE_SCALE_RAD_S,
        "wheel_speed_max_rpm": wheel * params.wheel_speed_limit_rpm,
        "stored_charge_wh": charge * params.battery_capacity_wh,
    }
