"""Calibrate the LEO surrogate's empirical constants against Basilisk (``opsrl calibrate leo``).

Everything physical in the surrogate comes from :class:`LEOParams` (inertia from the mass and
box, panel power, load, wheel inertia and limits, gains, battery). What is left is fitted here
from Basilisk rollouts (:class:`BasiliskLEOSim` with per-second traces) of fixed mode
sequences from random initial conditions, for the nominal 330 kg spacecraft and, to check that
the physical scaling carries over, 200 kg and 400 kg variants (paper Table 5's mass range):

* ``decay_scale``: the settled error's decay rate after the slew window, measured as the
  log-slope of |sigma_BR| between 80 s and the 1e-5 floor in every slew, over the slow root of
  the linearised MRP feedback for the eigen-axis inertia; median over slews.
* ``dump_efficiency``: from desaturation decisions started at rest in sun pointing with large
  wheel momentum: delivered |h_s| over requested (|h_s| - hs_min). (The pulse schedule itself
  is the flight software's, modelled exactly in the surrogate.)
* ``torque_scale``: the effective wheel torque limit during slews, by a grid search minimising
  the end-of-decision wheel-speed error of open-loop surrogate rollouts against Basilisk
  (the sun-pointing roll about the panel normal is path dependent and sets this error);
  the physical value 1 is kept unless another is better by ``TORQUE_SCALE_MARGIN_PCT``.

The report (per-mass fits and residual errors) is printed and stored with the constants.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.tasks.base import ConfigError
from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOInitialCondition, LEOParams

MASSES_KG = (200.0, 330.0, 400.0)
SLEW_SEQUENCE = (0, 1, 0, 2, 0, 1, 1, 0)
TORQUE_SCALE_MARGIN_PCT = 0.5  # improvement [% points] needed to move off torque_scale = 1


def _fresh_sim(params: LEOParams) -> Any:
    """A new BasiliskLEOSim per rollout (~10 ms).

    A re-used one skips a dump that starts at the same simulated time as the last request
    before its reset (lastDeltaHInMsgTime survives).
    """
    from opsrl.tasks.leo.basilisk import BasiliskLEOSim

    return BasiliskLEOSim(params, record_trace=True)


def _slew_decay_ratios(params: LEOParams, trace: dict[str, Any], axis_inertia: float) -> float:
    """Observed tail decay rate over the linearised slow root (nan if unmeasurable)."""
    t = trace["time_s"] - trace["time_s"][0]
    s = trace["sigma_BR_norm"]
    sel = (t >= sur.SLEW_WINDOW_S) & (s > 1e-5)
    if sel.sum() < 10 or s[sel][0] < 1e-4:
        return math.nan
    slope = -np.polyfit(t[sel], np.log(s[sel]), 1)[0]
    b, k = params.mrp_p_nms / axis_inertia, params.mrp_k_nm / (4 * axis_inertia)
    return float(slope / (0.5 * (b - math.sqrt(max(b * b - 4 * k, 0.0)))))


def _rollout_pair(
    params: LEOParams, ics: list[LEOInitialCondition], modes: tuple[int, ...]
) -> tuple[list[list[dict[str, Any]]], list[np.ndarray]]:
    """Basilisk summaries (with traces) per IC, and the stacked wheel speeds (decisions, 3)."""
    out, wheels = [], []
    for ic in ics:
        sim = _fresh_sim(params)
        sim.reset(ic)
        rows = [sim.step(m) for m in modes]
        out.append(rows)
        wheels.append(np.array([r["wheel_speed_rpm"] for r in rows]))
    return out, wheels


def _surrogate_wheels(
    params: LEOParams,
    ics: list[LEOInitialCondition],
    modes: tuple[int, ...],
    consts: sur.SurrogateConstants,
) -> np.ndarray:
    state = sur.initial_state(ics, params, consts)
    res = []
    for m in modes:
        state, *_ = sur.step(state, np.full(len(ics), m), params, consts, np)
        res.append(state.wheel_speed_rpm)
    return np.stack(res, axis=1)  # (n_ic, decisions, 3)


def _wheel_error_pct(sw: np.ndarray, bw: list[np.ndarray]) -> float:
    b = np.stack(bw)
    ref = np.maximum(np.linalg.norm(b, axis=-1), 100.0)
    return float(np.mean(100.0 * np.linalg.norm(sw - b, axis=-1) / ref))


def _dump_ics(params: LEOParams, rng: np.random.Generator, n: int) -> list[LEOInitialCondition]:
    ics = []
    for _ in range(n):
        ic = params.replace(ic="random").sample(rng)
        d = rng.standard_normal(3)
        d /= np.linalg.norm(d)
        speed = rng.uniform(800.0, 2000.0)
        w = d * speed
        ics.append(dataclasses.replace(ic, wheel_speed_rpm=(float(w[0]), float(w[1]), float(w[2]))))
    return ics


def calibrate(
    quick: bool = False, seed: int = 0, verbose: bool = True
) -> tuple[sur.SurrogateConstants, dict[str, Any]]:
    """Fit the constants; returns them and a plain-data report."""
    t_start = time.perf_counter()
    n_ic = 4 if quick else 16
    masses = (330.0,) if quick else MASSES_KG
    rng = np.random.default_rng(seed)
    js = None
    per_mass: dict[str, Any] = {}
    decay_all, eff_all = [], []
    slew_data = []
    for mass in masses:
        params = LEOParams(mass_kg=mass)
        js = sur.wheel_inertia_kg_m2(params)
        ics = [params.replace(ic="random").sample(rng) for _ in range(n_ic)]
        rows, bw = _rollout_pair(params, ics, SLEW_SEQUENCE)
        # Decay ratios: eigen-axis inertia from the error at the window's end is not in the
        # trace, so use the mean of the principal inertias (ratios agree to a few %).
        i_mean = float(np.mean(np.diag(params.inertia_kg_m2)))
        ratios = [_slew_decay_ratios(params, r["trace"], i_mean) for run in rows for r in run]
        ratios = [x for x in ratios if math.isfinite(x)]
        # Dumps from rest in sun pointing.
        dump_ics = _dump_ics(params, rng, n_ic)
        effs = []
        for ic in dump_ics:
            sim = _fresh_sim(params)
            sim.reset(ic)
            sim.step(1)
            before = sim.step(1)
            out = sim.step(2)
            h0 = js * np.linalg.norm(before["wheel_speed_rpm"]) * sur.RPM_TO_RAD_S
            h = js * np.linalg.norm(out["trace"]["wheel_speed_rpm"], axis=1) * sur.RPM_TO_RAD_S
            req = h0 - params.hs_min_nms
            if req < 0.5:
                continue
            effs.append((h0 - h[-1]) / req)
        per_mass[f"{mass:.0f}"] = {
            "decay_scale": float(np.median(ratios)) if ratios else math.nan,
            "dump_efficiency": float(np.median(effs)) if effs else math.nan,
            "n_slews": len(ratios),
            "n_dumps": len(effs),
        }
        decay_all += ratios
        eff_all += effs
        slew_data.append((params, ics, bw))
        if verbose:
            print(f"mass {mass:.0f} kg: {per_mass[f'{mass:.0f}']}")

    base = sur.SurrogateConstants(
        decay_scale=float(np.median(decay_all)),
        dump_efficiency=float(np.median(eff_all)),
    )
    grid = (0.8, 0.9, 1.0, 1.1, 1.2) if not quick else (0.9, 1.0, 1.1)
    scores = {}
    for g in grid:
        c = dataclasses.replace(base, torque_scale=g)
        scores[g] = float(
            np.mean(
                [
                    _wheel_error_pct(_surrogate_wheels(p, ics, SLEW_SEQUENCE, c), bw)
                    for p, ics, bw in slew_data
                ]
            )
        )
    best = min(scores, key=scores.__getitem__)
    if scores[best] > scores[1.0] - TORQUE_SCALE_MARGIN_PCT:
        best = 1.0  # keep the physical u_max unless the data clearly favour another value
    consts = dataclasses.replace(base, torque_scale=best)
    for (p, ics, bw), mass in zip(slew_data, masses, strict=True):
        per_mass[f"{mass:.0f}"]["wheel_err_pct_mean"] = _wheel_error_pct(
            _surrogate_wheels(p, ics, SLEW_SEQUENCE, consts), bw
        )
    report = {
        "per_mass": per_mass,
        "torque_scale_grid_wheel_err_pct": {f"{k:.2f}": v for k, v in scores.items()},
        "sequence": list(SLEW_SEQUENCE),
        "n_ic_per_mass": n_ic,
        "seed": seed,
        "quick": quick,
        "seconds": time.perf_counter() - t_start,
    }
    if verbose:
        print(f"torque_scale grid (mean wheel error %): {scores}")
        print(f"constants: {dataclasses.asdict(consts)}")
        print(f"({report['seconds']:.1f} s)")
    return consts, report


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``opsrl calibrate leo`` (every option with its default)."""
    ap = argparse.ArgumentParser(prog="opsrl calibrate leo", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=sur.DEFAULT_CALIBRATION,
        help="JSON to write (default: %(default)s)",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="nominal mass only, fewer rollouts (default: off)",
    )
    ap.add_argument(
        "--seed", type=int, default=0, help="seed of the rollouts' ICs (default: %(default)s)"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    """``opsrl calibrate leo``: fit the surrogate's constants to Basilisk and write the JSON."""
    args = build_parser().parse_args(argv)
    if not args.out.parent.is_dir():  # refuse before minutes of rollouts, not after
        raise ConfigError("out", str(args.out), "its folder does not exist")
    if args.out.is_dir():
        raise ConfigError("out", str(args.out), "is a folder; name the JSON file to write")
    consts, report = calibrate(quick=args.quick, seed=args.seed)
    consts.save(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
