"""``opsrl plan``, ``opsrl verify-procedure`` and ``opsrl export`` (parsers and commands).

:func:`add_parsers` adds the three subcommands to ``opsrl``'s parser; heavy imports happen
only when a command runs. Bad input raises :class:`ConfigError` (exit 2 in ``opsrl.cli``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from opsrl.tasks.base import ConfigError


def _say(msg: str) -> None:
    print(msg, file=sys.stderr)


def add_parsers(sub: Any) -> None:
    """Add ``plan``, ``verify-procedure`` and ``export`` to the subparsers ``sub``."""
    p = sub.add_parser("plan", help="plan an operations procedure with the ground simulator")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--run", help="a run directory (PPO; shielded if it was trained so) (default: none)"
    )
    src.add_argument(
        "--policy", help="a baseline: heuristic | random | always-science (default: none)"
    )
    src.add_argument("--timeline", help="a GA timeline file (opsrl-timeline/1) (default: none)")
    p.add_argument(
        "--task", help="task (needed with --policy; checked against --run) (default: none)"
    )
    p.add_argument(
        "--obs-model", dest="obs_model", help="observation model of --policy (default: ldr)"
    )
    p.add_argument(
        "--shield",
        action="store_true",
        help="run --policy / --timeline behind the task's shield (default: off)",
    )
    p.add_argument("--shield-lambda", dest="shield_lambda", type=float, default=1.0,
                   help="lambda of that shield (default: %(default)s)")  # fmt: skip
    p.add_argument(
        "--shield-file", dest="shield_file", help="behind this shield file instead (default: none)"
    )
    p.add_argument(
        "--start", default="demo", help="demo | random | STATE_FILE (default: %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of --start random (default: %(default)s)"
    )
    p.add_argument(
        "--horizon", default="3orbits", help="N decisions or <k>orbits (default: %(default)s)"
    )
    p.add_argument("--backend", help="ground simulator (default: the task's, e.g. surrogate)")
    p.add_argument("--out", required=True, help="procedure directory (PROC_DIR) (required)")
    p.add_argument(
        "--force", action="store_true", help="replace a PROC_DIR opsrl made (default: off)"
    )
    p.set_defaults(func=cmd_plan)

    v = sub.add_parser("verify-procedure", help="replay a procedure open loop against the limits")
    v.add_argument("procedure", help="procedure.json (from opsrl plan, or hand-edited)")
    v.add_argument("--backend", help="replay backend (default: the procedure's), e.g. basilisk")
    v.add_argument(
        "--dispersions", help="NAME=LO:HI,... uniform parameter dispersions (default: none)"
    )
    v.add_argument(
        "--samples", type=int, default=50, help="dispersion samples (default: %(default)s)"
    )
    v.add_argument("--seed", type=int, default=0, help="seed of the samples (default: %(default)s)")
    v.add_argument("--jobs", type=int, help="worker processes (default: 2 for basilisk, else 1)")
    v.add_argument("--no-progress", action="store_true", help="no progress bar (default: show it)")
    v.set_defaults(func=cmd_verify)

    e = sub.add_parser("export", help="export a run's policy (+ shield) for onboard use")
    e.add_argument("--run", required=True, help="a run directory (required)")
    e.add_argument(
        "--out", required=True, help="policy.npz (plain arrays, never pickles) (required)"
    )
    e.add_argument(
        "--onnx", help="also write the network as ONNX (e.g. policy.onnx) (default: none)"
    )
    e.set_defaults(func=cmd_export)


def _spec(args: argparse.Namespace) -> Any:
    from opsrl.procedures import plan

    lam = args.shield_lambda if args.shield else None
    if args.run:
        if args.shield or args.shield_file or args.obs_model:
            raise ConfigError("run", args.run, "--run uses its own shield and observation model")
        spec = plan.policy_from_run(Path(args.run))
    elif args.timeline:
        spec = plan.policy_from_timeline(Path(args.timeline), lam, args.shield_file)
    else:
        if not args.task:
            raise ConfigError("task", None, "--policy needs --task")
        spec = plan.policy_named(
            args.policy, args.task, args.obs_model or "ldr", lam, args.shield_file, args.seed
        )
    if args.task and args.task != spec.task:
        raise ConfigError("task", args.task, f"the policy is for task {spec.task!r}")
    return spec


def cmd_plan(args: argparse.Namespace) -> int:
    """``opsrl plan``: write procedure.json, procedure.csv, timeline.png and summary.txt."""
    from opsrl.agents import rundir
    from opsrl.procedures import procedure
    from opsrl.procedures.plan import plan

    rundir.check_out(Path(args.out), force=args.force)  # before any simulation
    doc = plan(_spec(args), args.start, args.horizon, args.backend, args.seed)
    out = procedure.write_dir(
        Path(args.out), doc, force=args.force, figure=procedure.timeline_figure(doc)
    )
    print(procedure.summary_text(doc))
    _say(f"procedure: {out / procedure.PROCEDURE_JSON}  (verify: opsrl verify-procedure ...)")
    return 0


def _fmt_verification(v: Any, doc: dict[str, Any]) -> str:
    lines = [
        f"replayed {v.decisions}/{v.planned} decisions open loop on {v.backend}"
        + (f"; FAILED: {v.failure}" if v.failure else "")
    ]
    for c in v.crossings:
        d = doc["decisions"][c.decision]
        lines.append(
            f"  CROSSED {c.kind} limit {c.limit} at decision {c.decision} "
            f"({d.get('utc_start', '?')}, mode {d['mode']}): value {c.value:.6g}, "
            f"margin {c.margin:.4g} ({c.count} decisions beyond it)"
        )
    if not v.crossings:
        lines.append("  no operational or safety limit crossed")
    lines.append("worst margins:")
    for name, (m, i) in v.worst_margins.items():
        lines.append(f"  {name}: {m:.6g} (decision {i})")
    lines.append("predicted vs replayed, max |difference|:")
    for k, dv in v.differences.items():
        lines.append(f"  {k}: {dv:.6g}")
    verdict = "SAFETY LIMIT CROSSED" if v.safety_crossed else "clean (no safety limit crossed)"
    lines.append(f"verdict: {verdict}")
    return "\n".join(lines)


def cmd_verify(args: argparse.Namespace) -> int:
    """``opsrl verify-procedure``: exit 0 clean, 1 a safety limit crossed, 2 bad input."""
    from opsrl.procedures import procedure, verify

    doc, task, _ = procedure.load(Path(args.procedure))
    ranges = verify.parse_dispersions(args.dispersions, task) if args.dispersions else None
    if args.backend and args.backend not in task.backends:
        raise ConfigError(
            "backend", args.backend, f"task {task.name!r} has {sorted(task.backends)}"
        )
    v, _ = verify.replay(doc, args.backend, where=args.procedure)
    print(_fmt_verification(v, doc))
    crossed = v.safety_crossed
    if ranges is not None:
        res = _disperse(doc, ranges, args)
        print(f"dispersions ({args.samples} samples, seed {args.seed}, {res.backend}):")
        print(f"  {'limit':<42} {'k/n':>7} {'P(cross)':>9}  95 % Clopper-Pearson")
        safety = {lim["name"] for lim in doc["limits"] if lim["kind"] == "safety"} | {"failure"}
        for r in res.table():
            print(
                f"  {r['limit']:<42} {r['k']:>3}/{r['n']:<3} {r['p']:>9.3f}  "
                f"[{r['lo']:.3f}, {r['hi']:.3f}]"
            )
            crossed |= r["limit"] in safety and r["k"] > 0
    return 1 if crossed else 0


def _disperse(doc: dict[str, Any], ranges: dict[str, Any], args: argparse.Namespace) -> Any:
    from opsrl.procedures import verify

    if args.no_progress:
        return verify.disperse(doc, ranges, args.samples, args.seed, args.backend, args.jobs)
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        tid = bar.add_task("dispersion samples", total=args.samples)
        return verify.disperse(
            doc, ranges, args.samples, args.seed, args.backend, args.jobs,
            progress=lambda done, total: bar.update(tid, completed=done),
        )  # fmt: skip


def cmd_export(args: argparse.Namespace) -> int:
    """``opsrl export``: the run's policy network and shield table as plain arrays (+ ONNX)."""
    from opsrl.procedures.export import export_run

    info = export_run(Path(args.run), Path(args.out), Path(args.onnx) if args.onnx else None)
    shielded = "with its shield" if info["shielded"] else "unshielded"
    print(
        f"exported {info['task']} policy ({info['obs_model']}, layers {info['layers']}, "
        f"{shielded}) to {info['npz']}" + (f" and {info['onnx']}" if info["onnx"] else "")
    )
    return 0
