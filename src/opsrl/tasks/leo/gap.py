"""Simulation gap between the LEO surrogate and the Basilisk backend (design.md: measured).

The same policies (fixed mode sequences and a simple rule) run on both backends from the same
initial conditions (the demonstration IC and a few random ones); per decision we compare the
state summaries and report, per policy:

* battery: |charge_surrogate - charge_basilisk| [W h], max over the horizon;
* wheels: |Omega_s - Omega_b| (vector norm) [rpm] and the same relative to |Omega_b| [%],
  where |Omega_b| is floored at 100 rpm so that near-zero wheels do not inflate percentages;
  also the error of the norm |Omega| [%] and of the largest wheel speed max_i |Omega_i| (what
  the reduced observation, paper Eq. 19, and the Table 1 thresholds see) [%];
* attitude: ||sigma_BR_nadir|_s - |sigma_BR_nadir|_b| (MRP);
* reward: |episode reward_s - episode reward_b| (paper Eq. 18, -1 on failure, episode ends);
* failure: whether both backends fail at the same decision with the same reason.

Each figure is given over one orbit (ceil(T_orbit / decision_dt) decisions) and over the
longer horizon (``--steps``, default a whole 540-decision episode). Both rollouts stop at the
first failure of either backend. Targets (issue): reward within 0.05, battery within 1 W h and
wheel speed within 10 % over one orbit.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOInitialCondition, LEOParams

# policy(k, summary) -> modes (N,): k the decision index, summary batched (N, ...) arrays.
Policy = Callable[[int, dict[str, Any]], np.ndarray]
WHEEL_FLOOR_RPM = 100.0


def sequence_policy(pattern: Sequence[int]) -> Policy:
    """Open-loop policy repeating ``pattern``."""
    pat = tuple(int(m) for m in pattern)

    def act(k: int, summ: dict[str, Any]) -> np.ndarray:
        return np.full(len(summ["stored_charge_wh"]), pat[k % len(pat)], dtype=np.int64)

    return act


def rule_policy(charge_below_wh: float = 6.0, desat_above_rpm: float = 1000.0) -> Policy:
    """Charge if charge < 6 W h, else desaturate if any wheel > 1000 rpm, else science."""

    def act(k: int, summ: dict[str, Any]) -> np.ndarray:
        q = np.asarray(summ["stored_charge_wh"])
        w = np.max(np.abs(np.asarray(summ["wheel_speed_rpm"])), axis=-1)
        return np.where(q < charge_below_wh, 1, np.where(w > desat_above_rpm, 2, 0)).astype(
            np.int64
        )

    return act


def default_policies() -> dict[str, Policy]:
    return {
        "science": sequence_policy([0]),
        "charge": sequence_policy([1]),
        "alternating": sequence_policy([0, 1]),
        "desat_block": sequence_policy([0, 0, 0, 0, 2, 2, 1, 1]),
        "rule": rule_policy(),
    }


def _record(summ: dict[str, Any], i: int) -> dict[str, Any]:
    return {
        "stored_charge_wh": float(np.asarray(summ["stored_charge_wh"])[i]),
        "wheel_speed_rpm": np.asarray(summ["wheel_speed_rpm"], dtype=float)[i].tolist(),
        "sigma_nadir_norm": float(np.linalg.norm(np.asarray(summ["sigma_BR_nadir"])[i])),
        "eclipse": float(np.asarray(summ["eclipse"])[i]),
    }


def rollout_basilisk(
    params: LEOParams, ic: LEOInitialCondition, policy: Policy, n_steps: int, sim: Any = None
) -> list[dict[str, Any]]:
    """Rows (reset first) of one Basilisk episode; stops after a failure.

    Pass ``sim=None`` (a fresh simulation, ~10 ms to build): a re-used BasiliskLEOSim skips
    the dump of a desaturation that starts at the same simulated time as the last dump request
    before its reset (``thrMomentumDumping.lastDeltaHInMsgTime`` survives ``reset``).
    """
    from opsrl.tasks.leo.basilisk import BasiliskLEOSim

    sim = sim or BasiliskLEOSim(params, record_trace=False)
    out = sim.reset(ic)
    rows = [dict(_record(_batch1(out), 0), mode=-1, reward=0.0, failure=0)]
    for k in range(n_steps):
        mode = int(policy(k, _batch1(out))[0])
        out = sim.step(mode)
        code = sur.FAILURE_REASONS.index(out["failure_reason"] or "none")
        rows.append(dict(_record(_batch1(out), 0), mode=mode, reward=out["reward"], failure=code))
        if code:
            break
    return rows


def _batch1(out: dict[str, Any]) -> dict[str, Any]:
    return {
        k: np.asarray(out[k])[None]
        for k in ("stored_charge_wh", "wheel_speed_rpm", "sigma_BR_nadir", "eclipse")
    }


def rollout_surrogate(
    params: LEOParams,
    ics: Sequence[LEOInitialCondition],
    policy: Policy,
    n_steps: int,
    consts: sur.SurrogateConstants,
) -> list[list[dict[str, Any]]]:
    """Rows per IC of a batched surrogate episode; each stops after its failure."""
    state = sur.initial_state(ics, params, consts)
    summ = sur.summary(state, np)
    rows = [[dict(_record(summ, i), mode=-1, reward=0.0, failure=0)] for i in range(len(ics))]
    alive = np.ones(len(ics), dtype=bool)
    for k in range(n_steps):
        modes = policy(k, summ)
        state, reward, failure, _ = sur.step(state, modes, params, consts, np)
        summ = sur.summary(state, np)
        for i in (int(j) for j in np.flatnonzero(alive)):
            rows[i].append(
                dict(
                    _record(summ, i),
                    mode=int(modes[i]),
                    reward=float(reward[i]),
                    failure=int(failure[i]),
                )
            )
        alive &= failure == 0
        if not alive.any():
            break
    return rows


def compare_rows(
    rs: list[dict[str, Any]], rb: list[dict[str, Any]], n_orbit: int
) -> dict[str, dict[str, float]]:
    """Error metrics of one surrogate vs one Basilisk rollout, over one orbit and overall."""
    n = min(len(rs), len(rb))
    res: dict[str, dict[str, float]] = {}
    for label, m in (("orbit", min(n, n_orbit + 1)), ("horizon", n)):
        dq = [abs(rs[k]["stored_charge_wh"] - rb[k]["stored_charge_wh"]) for k in range(m)]
        dw, dwp, dnp, dmp, ds = [], [], [], [], []
        for k in range(m):
            ws, wb = np.array(rs[k]["wheel_speed_rpm"]), np.array(rb[k]["wheel_speed_rpm"])
            err = float(np.linalg.norm(ws - wb))
            ref = max(float(np.linalg.norm(wb)), WHEEL_FLOOR_RPM)
            dw.append(err)
            dwp.append(100.0 * err / ref)
            dnp.append(100.0 * abs(float(np.linalg.norm(ws) - np.linalg.norm(wb))) / ref)
            ref_max = max(float(np.max(np.abs(wb))), WHEEL_FLOOR_RPM)
            dmp.append(100.0 * abs(float(np.max(np.abs(ws)) - np.max(np.abs(wb)))) / ref_max)
            ds.append(abs(rs[k]["sigma_nadir_norm"] - rb[k]["sigma_nadir_norm"]))
        rew_s = sum(r["reward"] for r in rs[1:m])
        rew_b = sum(r["reward"] for r in rb[1:m])
        fs = next((k for k in range(m) if rs[k]["failure"]), -1)
        fb = next((k for k in range(m) if rb[k]["failure"]), -1)
        res[label] = {
            "decisions": float(m - 1),
            "battery_err_wh": float(max(dq)),
            "battery_err_end_wh": float(dq[-1]),
            "wheel_err_rpm": max(dw),
            "wheel_err_pct": max(dwp),
            "wheel_err_pct_end": dwp[-1],
            "wheel_norm_err_pct": max(dnp),
            "wheel_max_err_pct": max(dmp),
            "sigma_err": max(ds),
            "reward_basilisk": rew_b,
            "reward_surrogate": rew_s,
            "reward_diff": abs(rew_s - rew_b),
            "failure_agrees": float(
                fs == fb and (fs < 0 or rs[fs]["failure"] == rb[fb]["failure"])
            ),
        }
    return res


def measure_gap(
    params: LEOParams | None = None,
    n_random: int = 3,
    seed: int = 0,
    n_steps: int | None = None,
    policies: dict[str, Policy] | None = None,
    consts: sur.SurrogateConstants | None = None,
) -> dict[str, Any]:
    """Run every policy on both backends from the demo IC + ``n_random`` random ICs.

    Returns plain data: ``{"params": ..., "n_orbit": int, "n_steps": int, "per_policy":
    {name: {"orbit": {metric: worst over ICs}, "horizon": {...}}}, "per_run": [...]}``.
    """
    params = params or LEOParams()
    consts = consts or sur.SurrogateConstants.load()
    policies = policies or default_policies()
    n_orbit = math.ceil(params.orbit_period_s / params.decision_dt_s)
    n_steps = n_steps or params.n_decisions
    rng = np.random.default_rng(seed)
    random_params = params.replace(ic="random")
    ics = [params.demonstration_ic()] + [random_params.sample(rng) for _ in range(n_random)]
    per_run: list[dict[str, Any]] = []
    per_policy: dict[str, Any] = {}
    for name, pol in policies.items():
        rows_s = rollout_surrogate(params, ics, pol, n_steps, consts)
        runs = []
        for i, ic in enumerate(ics):
            rows_b = rollout_basilisk(params, ic, pol, n_steps)
            cmp = compare_rows(rows_s[i], rows_b, n_orbit)
            runs.append(cmp)
            per_run.append({"policy": name, "ic": i, **cmp})
        per_policy[name] = {
            label: {
                key: (
                    min(r[label][key] for r in runs)
                    if key == "failure_agrees"
                    else max(r[label][key] for r in runs)
                )
                for key in runs[0][label]
            }
            for label in ("orbit", "horizon")
        }
    return {
        "params": {k: v for k, v in params.to_dict().items() if not isinstance(v, tuple)},
        "n_ics": len(ics),
        "n_orbit": n_orbit,
        "n_steps": n_steps,
        "per_policy": per_policy,
        "per_run": per_run,
    }


def targets_met(result: dict[str, Any]) -> dict[str, bool]:
    """The issue's targets, over one orbit, per policy."""
    return {
        name: (
            r["orbit"]["reward_diff"] <= 0.05
            and r["orbit"]["battery_err_wh"] <= 1.0
            and r["orbit"]["wheel_err_pct"] <= 10.0
        )
        for name, r in result["per_policy"].items()
    }


def print_table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    ok = targets_met(result)
    for label in ("orbit", "horizon"):
        n = result["n_orbit"] if label == "orbit" else result["n_steps"]
        table = Table(
            title=f"LEO surrogate vs Basilisk, worst of {result['n_ics']} ICs, {label} "
            f"({n} decisions)"
        )
        for col in (
            "policy",
            "battery Wh",
            "wheel rpm",
            "wheel %",
            "|wheel| %",
            "max wheel %",
            "sigma",
            "R basilisk",
            "R surrogate",
            "dR",
            "fail agrees",
            "target",
        ):
            table.add_column(col, justify="right")
        for name, r in result["per_policy"].items():
            m = r[label]
            table.add_row(
                name,
                f"{m['battery_err_wh']:.3f}",
                f"{m['wheel_err_rpm']:.1f}",
                f"{m['wheel_err_pct']:.1f}",
                f"{m['wheel_norm_err_pct']:.1f}",
                f"{m['wheel_max_err_pct']:.1f}",
                f"{m['sigma_err']:.4f}",
                f"{m['reward_basilisk']:.4f}",
                f"{m['reward_surrogate']:.4f}",
                f"{m['reward_diff']:.4f}",
                "yes" if m["failure_agrees"] else "no",
                ("met" if ok[name] else "NOT met") if label == "orbit" else "",
            )
        Console(width=170).print(table)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="opsrl gap leo", description=__doc__.split("\n")[0])
    ap.add_argument("--random-ics", type=int, default=3, help="random ICs besides the demo IC")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None, help="long horizon [decisions]")
    ap.add_argument("--calibration", type=Path, default=None, help="surrogate constants file")
    ap.add_argument("--json", type=Path, default=None, help="write the result here")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    result = measure_gap(
        n_random=args.random_ics,
        seed=args.seed,
        n_steps=args.steps,
        consts=sur.SurrogateConstants.load(args.calibration),
    )
    print_table(result)
    print(f"({time.perf_counter() - t0:.1f} s)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
