"""Simulation gap between the LEO surrogate and the Basilisk backend (design.md: measured).

The same policies (fixed mode sequences and a simple rule) run on both backends from the same
initial conditions; per run (one policy from one IC) we compare the state summaries at every
decision and keep the worst decision of the horizon:

* battery: |charge_surrogate - charge_basilisk| [W h];
* wheels: |Omega_s - Omega_b| (vector norm) [rpm] and the same relative to |Omega_b| [%] (the
  "per-axis" error: every axis counts), where |Omega_b| is floored at 100 rpm so that
  near-zero wheels do not inflate percentages; also the error of the norm |Omega| [%] and of
  the largest wheel speed max_i |Omega_i| (what the reduced observation, paper Eq. 19, and the
  Table 1 thresholds see) [%];
* attitude: ||sigma_BR_nadir|_s - |sigma_BR_nadir|_b| (MRP);
* reward: |episode reward_s - episode reward_b| (paper Eq. 18, -1 on failure, episode ends);
* failure: whether both backends fail at the same decision with the same reason.

**Held-out distribution.** By default the initial conditions are ``--random-ics 20`` random
ICs drawn with ``--seed`` :data:`HELD_OUT_SEED` (``LEOParams.sample``), a seed that neither the
calibration (``opsrl calibrate leo``: seed 0) nor the parity tests (seed 11) draw from, and the
report gives, per policy and per quantity, the median, the 90th percentile and the maximum over
those ICs (not only the worst of a few). ``--param NAME=VALUE`` (repeatable) changes a
:class:`LEOParams` field, e.g. Table 5's corners ``--param mass_kg=200 --param load_w=7``;
``--corners`` runs the nominal case and the four corners of Table 5 (mass 200/400 kg x load
3/7 W) in one go. Basilisk rollouts run in ``--jobs`` worker processes (one simulation per
process, Basilisk's rule).

Each figure is given over one orbit (ceil(T_orbit / decision_dt) decisions) and, when
``--steps`` is longer, over that horizon too. Both rollouts stop at the first failure of
either backend. Targets (issue 10, over one orbit): per-axis wheel error 90th percentile
<= 10 % and maximum <= 25 %, battery within 0.1 W h, reward difference within 1e-3.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.jobs import Job, run_jobs
from opsrl.tasks.base import ConfigError
from opsrl.tasks.base import parse_param as _parse_param
from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOInitialCondition, LEOParams

# policy(k, summary) -> modes (N,): k the decision index, summary batched (N, ...) arrays.
Policy = Callable[[int, dict[str, Any]], np.ndarray]
WHEEL_FLOOR_RPM = 100.0
HELD_OUT_SEED = 2026  # calibrate.py draws its ICs from seed 0, the parity tests from seed 11
DEFAULT_RANDOM_ICS = 20
# Table 5's LEO robustness range (paper Sec. V.C): mass 200-400 kg, load 3-7 W.
TABLE5_CORNERS: tuple[dict[str, float], ...] = (
    {"mass_kg": 200.0, "load_w": 3.0},
    {"mass_kg": 200.0, "load_w": 7.0},
    {"mass_kg": 400.0, "load_w": 3.0},
    {"mass_kg": 400.0, "load_w": 7.0},
)
# The quantities whose distribution over ICs is reported (worst decision of each run).
QUANTITIES: dict[str, str] = {
    "reward_diff": "reward diff",
    "battery_err_wh": "battery Wh",
    "wheel_err_pct": "wheel %",
    "wheel_max_err_pct": "max|Omega_i| %",
    "wheel_norm_err_pct": "|Omega| %",
    "wheel_err_rpm": "wheel rpm",
    "sigma_err": "sigma",
}
STATS = ("median", "p90", "max")
# Issue 10's targets over one orbit: (quantity, statistic) -> bound.
TARGETS: dict[tuple[str, str], float] = {
    ("wheel_err_pct", "p90"): 10.0,
    ("wheel_err_pct", "max"): 25.0,
    ("battery_err_wh", "max"): 0.1,
    ("reward_diff", "max"): 1e-3,
}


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
    """The gap study's policies: science, charge, alternating, a desaturation block, the rule."""
    return {
        "science": sequence_policy([0]),
        "charge": sequence_policy([1]),
        "alternating": sequence_policy([0, 1]),
        "desat_block": sequence_policy([0, 0, 0, 0, 2, 2, 1, 1]),
        "rule": rule_policy(),
    }


# -- user input ----------------------------------------------------------------------------------
def parse_param(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` -> (name, value typed like the LEOParams field).

    :func:`opsrl.tasks.base.parse_param` on :class:`LEOParams`; ConfigError otherwise.
    """
    return _parse_param(text, LEOParams)


def params_from_args(pairs: Sequence[str], base: LEOParams | None = None) -> LEOParams:
    """LEOParams with every ``NAME=VALUE`` of ``pairs`` applied (validated: ConfigError)."""
    changes = dict(parse_param(p) for p in pairs)
    return (base or LEOParams()).replace(**changes)


def load_constants(path: str | Path | None) -> sur.SurrogateConstants:
    """Surrogate constants from a calibration file, validated (one ConfigError naming it).

    The file is data (never executed): a JSON object with a ``"constants"`` table (and an
    optional ``"report"``), or the bare table; every constant a finite number > 0, no unknown
    keys. ``None`` loads the packaged calibration.
    """
    if path is None:
        return sur.SurrogateConstants.load()
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise ConfigError("calibration", str(path), f"cannot be read ({e.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError("calibration", str(path), f"is not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError("calibration", str(path), "must hold a JSON object")
    table = data.get("constants", data)
    extra = set(data) - {"constants", "report"} if "constants" in data else set()
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: constants", table, "must be a JSON object")
    names = {f.name for f in dataclasses.fields(sur.SurrogateConstants)}
    unknown = sorted((set(table) - names) | extra)
    if unknown:
        raise ConfigError(
            f"{path}: {unknown[0]}",
            table.get(unknown[0], data.get(unknown[0])),
            f"unknown key; the constants are {sorted(names)}",
        )
    values = {}
    for k, v in table.items():
        ok = isinstance(v, int | float) and not isinstance(v, bool)
        if not ok or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{path}: {k}", v, "must be a finite number > 0")
        values[k] = float(v)
    return sur.SurrogateConstants(**values)


# -- rollouts -------------------------------------------------------------------------------------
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


BASILISK_JOB = "opsrl.tasks.leo.gap:basilisk_job"
"""The job function of one Basilisk rollout (run by :func:`opsrl.jobs.run_jobs`)."""


def basilisk_job(cfg: dict[str, Any]) -> dict[str, Any]:
    """One Basilisk rollout of a named default policy: ``{"rows": ...}`` (a worker's job).

    ``cfg``: ``params`` (LEOParams), ``ic`` (LEOInitialCondition), ``policy`` (a name of
    :func:`default_policies`), ``n_steps``.
    """
    policy = default_policies()[cfg["policy"]]
    return {"rows": rollout_basilisk(cfg["params"], cfg["ic"], policy, cfg["n_steps"])}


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
    for ic in ics:
        params.check_initial_condition(ic)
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
        # np.max propagates NaN (the builtin max may drop it, depending on its position).
        res[label] = {
            "decisions": float(m - 1),
            "battery_err_wh": float(np.max(dq)),
            "battery_err_end_wh": float(dq[-1]),
            "wheel_err_rpm": float(np.max(dw)),
            "wheel_err_pct": float(np.max(dwp)),
            "wheel_err_pct_end": float(dwp[-1]),
            "wheel_norm_err_pct": float(np.max(dnp)),
            "wheel_max_err_pct": float(np.max(dmp)),
            "sigma_err": float(np.max(ds)),
            "reward_basilisk": rew_b,
            "reward_surrogate": rew_s,
            "reward_diff": abs(rew_s - rew_b),
            "failure_agrees": float(
                fs == fb and (fs < 0 or rs[fs]["failure"] == rb[fb]["failure"])
            ),
        }
    return res


def distribution(values: Sequence[float]) -> dict[str, float]:
    """Median, 90th percentile (linear interpolation) and maximum; NaN if any value is NaN."""
    v = np.asarray(values, dtype=float)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return dict.fromkeys(STATS, math.nan)
    return {
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90.0)),
        "max": float(np.max(v)),
    }


def held_out_ics(
    params: LEOParams, n_random: int, seed: int, demo: bool = False
) -> list[LEOInitialCondition]:
    """``n_random`` random ICs from ``seed`` (the demonstration IC first if ``demo``)."""
    rng = np.random.default_rng(seed)
    random_params = params.replace(ic="random")
    head = [params.demonstration_ic()] if demo else []
    return head + [random_params.sample(rng) for _ in range(n_random)]


def _run_basilisk(
    jobs: list[tuple[LEOParams, LEOInitialCondition, str, int]],
    policies: dict[str, Policy],
    n_workers: int,
    progress: Callable[[], None],
) -> list[list[dict[str, Any]]]:
    """Basilisk rollouts of ``jobs``, in order; worker processes when ``n_workers > 1``."""
    if n_workers <= 1 or len(jobs) <= 1:
        out = []
        for params, ic, name, n_steps in jobs:
            out.append(rollout_basilisk(params, ic, policies[name], n_steps))
            progress()
        return out
    # the job runner's forkserver pool: a clean interpreter forks each worker (no inherited
    # numba / JAX threads); each builds its own Basilisk simulations. Ctrl-C stops it at once.
    work = [
        Job(BASILISK_JOB, {"params": p, "ic": ic, "policy": name, "n_steps": n}, name=str(i))
        for i, (p, ic, name, n) in enumerate(jobs)
    ]
    res = run_jobs(work, workers=n_workers, progress=False, on_result=lambda _j, _r: progress())
    res.raise_if_failed("gap")
    return [res.results[w.key]["rows"] for w in work]


def measure_gap(
    params: LEOParams | None = None,
    n_random: int = DEFAULT_RANDOM_ICS,
    seed: int = HELD_OUT_SEED,
    n_steps: int | None = None,
    policies: dict[str, Policy] | None = None,
    consts: sur.SurrogateConstants | None = None,
    demo: bool = False,
    jobs: int = 1,
    progress: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Run every policy on both backends from ``n_random`` held-out random ICs (+ demo IC).

    ``n_steps`` defaults to one orbit. ``jobs`` > 1 runs the Basilisk rollouts in that many
    worker processes (only for the default policies, which the workers rebuild by name).
    ``progress`` is called once per finished Basilisk rollout.

    Returns plain data: ``{"params": ..., "n_ics": int, "n_orbit": int, "n_steps": int,
    "per_policy": {name: {"orbit": {metric: worst over ICs}, "horizon": {...}}},
    "distribution": {name: {"orbit": {quantity: {"median", "p90", "max"}}, "horizon": ...}},
    "per_run": [...]}``.
    """
    params = params or LEOParams()
    consts = consts or sur.SurrogateConstants.load()
    named = policies is None
    policies = policies or default_policies()
    if n_random < 0:
        raise ConfigError("random_ics", n_random, "must be >= 0")
    n_orbit = math.ceil(params.orbit_period_s / params.decision_dt_s)
    n_steps = n_orbit if n_steps is None else n_steps
    if n_steps < 1:
        raise ConfigError("steps", n_steps, "must be >= 1")
    ics = held_out_ics(params, n_random, seed, demo)
    if not ics:
        raise ConfigError("random_ics", n_random, "no initial condition to compare (use >= 1)")
    for ic in ics:
        params.check_initial_condition(ic)
    rows_s = {
        name: rollout_surrogate(params, ics, pol, n_steps, consts) for name, pol in policies.items()
    }
    job_list = [(params, ic, name, n_steps) for name in policies for ic in ics]
    rows_b = _run_basilisk(job_list, policies, jobs if named else 1, progress or (lambda: None))
    per_run: list[dict[str, Any]] = []
    per_policy: dict[str, Any] = {}
    dist: dict[str, Any] = {}
    for p_idx, name in enumerate(policies):
        runs = []
        for i in range(len(ics)):
            cmp = compare_rows(rows_s[name][i], rows_b[p_idx * len(ics) + i], n_orbit)
            runs.append(cmp)
            per_run.append({"policy": name, "ic": i, **cmp})
        per_policy[name] = {
            label: {
                key: float(
                    np.min([r[label][key] for r in runs])
                    if key == "failure_agrees"
                    else np.max([r[label][key] for r in runs])
                )
                for key in runs[0][label]
            }
            for label in ("orbit", "horizon")
        }
        dist[name] = {
            label: {q: distribution([r[label][q] for r in runs]) for q in QUANTITIES}
            for label in ("orbit", "horizon")
        }
    return {
        "params": {k: v for k, v in params.to_dict().items() if not isinstance(v, tuple)},
        "seed": seed,
        "n_ics": len(ics),
        "demo_ic": demo,
        "n_orbit": n_orbit,
        "n_steps": n_steps,
        "per_policy": per_policy,
        "distribution": dist,
        "per_run": per_run,
    }


def targets_met(result: dict[str, Any]) -> dict[str, bool]:
    """Issue 10's targets (:data:`TARGETS`) over one orbit, per policy (NaN is never met)."""
    return {
        name: all(
            math.isfinite(d["orbit"][q][s]) and d["orbit"][q][s] <= bound
            for (q, s), bound in TARGETS.items()
        )
        for name, d in result["distribution"].items()
    }


def case_label(params: dict[str, Any]) -> str:
    """'mass 330 kg, load 5 W' for a result's params."""
    return f"mass {params['mass_kg']:g} kg, load {params['load_w']:g} W"


def print_table(result: dict[str, Any], file: Any = None) -> None:
    """Print the gap table of one :func:`measure_gap` result with rich (to ``file`` or stdout)."""
    from rich.console import Console
    from rich.table import Table

    ok = targets_met(result)
    labels = ("orbit", "horizon") if result["n_steps"] > result["n_orbit"] else ("orbit",)
    for label in labels:
        n = min(result["n_orbit"], result["n_steps"]) if label == "orbit" else result["n_steps"]
        table = Table(
            title=f"LEO surrogate vs Basilisk, {case_label(result['params'])}: median / 90th "
            f"percentile / max over {result['n_ics']} ICs (seed {result['seed']}), worst "
            f"decision of {label} ({n} decisions)"
        )
        table.add_column("policy")
        for q in QUANTITIES:
            table.add_column(QUANTITIES[q], justify="right")
        table.add_column("fail agrees", justify="right")
        table.add_column("target", justify="right")
        for name, d in result["distribution"].items():
            cells = [_fmt_stats(q, d[label][q]) for q in QUANTITIES]
            table.add_row(
                name,
                *cells,
                "yes" if result["per_policy"][name][label]["failure_agrees"] else "no",
                ("met" if ok[name] else "NOT met") if label == "orbit" else "",
            )
        Console(width=220, file=file).print(table)


def _fmt_stats(q: str, st: dict[str, float]) -> str:
    fmt = {"reward_diff": ".4f", "battery_err_wh": ".3f", "sigma_err": ".4f"}.get(q, ".1f")
    return " / ".join(format(st[s], fmt) for s in STATS)


def markdown_table(results: Sequence[dict[str, Any]]) -> str:
    """README's gap table (median / p90 / max per quantity), one row per case and policy."""
    head = (
        "| case | policy | reward diff | battery Wh | wheel vector % (per axis) "
        "| max_i \\|Omega_i\\| % | \\|Omega\\| % | target |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for res in results:
        ok = targets_met(res)
        for name, d in res["distribution"].items():
            cells = [
                _fmt_stats(q, d["orbit"][q])
                for q in (
                    "reward_diff",
                    "battery_err_wh",
                    "wheel_err_pct",
                    "wheel_max_err_pct",
                    "wheel_norm_err_pct",
                )
            ]
            rows.append(
                f"| {case_label(res['params'])} | {name} | "
                + " | ".join(cells)
                + f" | {'met' if ok[name] else 'NOT met'} |\n"
            )
    return head + "".join(rows)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``opsrl gap leo`` (every option with its default)."""
    ap = argparse.ArgumentParser(prog="opsrl gap leo", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--random-ics",
        type=int,
        default=DEFAULT_RANDOM_ICS,
        help="held-out random ICs per case (default: %(default)s)",
    )
    ap.add_argument(
        "--seed",
        type=int,
        default=HELD_OUT_SEED,
        help="seed of the random ICs (default: %(default)s; calibration uses 0)",
    )
    ap.add_argument(
        "--demo", action="store_true", help="also run the demonstration IC (default: off)"
    )
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="horizon [decisions] (default: one orbit)",
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a LEOParams field (repeatable), e.g. --param mass_kg=200 --param load_w=7 "
        "(default: none)",
    )
    ap.add_argument(
        "--corners",
        action="store_true",
        help="also run Table 5's corners (mass 200/400 kg x load 3/7 W) (default: off)",
    )
    ap.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="surrogate constants file (default: the packaged surrogate_calibration.json)",
    )
    ap.add_argument(
        "--jobs", type=int, default=2, help="Basilisk worker processes (default: %(default)s)"
    )
    ap.add_argument(
        "--json", type=Path, default=None, help="write the result(s) here (default: none)"
    )
    ap.add_argument(
        "--markdown",
        type=Path,
        default=None,
        help="write README's gap table here (default: none)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar (default: show it)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """``opsrl gap leo``: measure the surrogate-Basilisk gap; print it, write JSON or Markdown."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.random_ics < 0 or (args.random_ics == 0 and not args.demo):
        raise ConfigError("random_ics", args.random_ics, "must be >= 1 (or >= 0 with --demo)")
    if args.steps is not None and args.steps < 1:
        raise ConfigError("steps", args.steps, "must be >= 1")
    if args.jobs < 1:
        raise ConfigError("jobs", args.jobs, "must be >= 1")
    base = params_from_args(args.param)
    cases = [base] + ([base.replace(**c) for c in TABLE5_CORNERS] if args.corners else [])
    consts = load_constants(args.calibration)
    for p in cases:  # refuse a bad IC before any rollout starts
        for ic in held_out_ics(p, args.random_ics, args.seed, args.demo):
            p.check_initial_condition(ic)
    t0 = time.perf_counter()
    n_rollouts = len(cases) * len(default_policies()) * (args.random_ics + int(args.demo))
    results = []
    from rich.console import Console
    from rich.progress import Progress

    with Progress(console=Console(stderr=True), transient=True, disable=args.no_progress) as bar:
        task = bar.add_task("Basilisk rollouts", total=n_rollouts)
        for p in cases:
            results.append(
                measure_gap(
                    p,
                    n_random=args.random_ics,
                    seed=args.seed,
                    n_steps=args.steps,
                    consts=consts,
                    demo=args.demo,
                    jobs=args.jobs,
                    progress=lambda: bar.advance(task),
                )
            )
    for res in results:
        print_table(res)
    print(f"({time.perf_counter() - t0:.1f} s)")
    if args.json:
        payload = results[0] if len(results) == 1 else results
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    if args.markdown:
        args.markdown.write_text(markdown_table(results))
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except ConfigError as e:
        print(f"opsrl gap leo: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
