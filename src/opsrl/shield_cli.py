"""``opsrl shield synth`` and ``opsrl shield verify``: argument parsing and printing.

Usage::

    opsrl shield synth --task leo --lambda 1.0 --out shield.json [--prism game.prism]
    opsrl shield synth --task stationkeep --kind game --out sk.json
    opsrl shield synth --task leo --estimate --episodes 256 --steps 200 --seed 0 --out est.json
    opsrl shield synth --from-prism model.prism --out mine.json
    opsrl shield verify shield.json [--prism-mdp game.mdp.prism]

``synth`` builds the task's safety game (``--kind mdp``: the expert safety MDP, uniform over
the declared successors or, with ``--estimate``, frequencies from simulated transitions;
``--kind game``: the environment picks successors adversarially) or imports a user's
one-module PRISM ``mdp`` (``--from-prism``; its ``label "fail"`` marks failure), solves
``--spec`` (default ``G !fail``; conjunctions of ``G lit`` and ``G (lit -> X lit)`` over the
state labels) and writes the lambda-shield (:func:`opsrl.envs.shield_workflow.synthesize_file`;
the file format is :mod:`opsrl.shields.shieldfile`). ``--prism BASE`` also writes
``BASE.smg.prism`` (the game, for PRISM-games) and ``BASE.mdp.prism`` (the shield-restricted
MDP, every state initial). Nothing is overwritten without ``--force``; all outputs are
computed first and then moved into place atomically.

``verify`` checks a shield file with Storm (:func:`opsrl.shields.verify.verify_file`):
``Pmax [F "fail"]`` under the shield per state against ours, and the stored values and table
against a re-solve. Exit 1 on any disagreement; bad input is a
:class:`~opsrl.tasks.base.ConfigError` (exit 2), naming the file, line and field.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.shields.abstraction import FAIL
from opsrl.shields.shieldfile import dump_document, prism_paths, write_files
from opsrl.shields.verify import verify_file
from opsrl.tasks.base import ConfigError, task_names

__all__ = ["add_parser", "cmd_synth", "cmd_verify"]


def _console() -> Any:
    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=160)


def cmd_synth(args: argparse.Namespace) -> int:
    """``opsrl shield synth``: write a shield file (and optional PRISM exports); returns 0."""
    from rich.table import Table

    from opsrl.envs.shield_workflow import synthesize_file  # imports the environments

    if not args.out:
        raise ConfigError("out", None, "--out shield.json is required")
    res = synthesize_file(
        task=args.task, from_prism=args.from_prism, lam=args.lam, kind=args.kind,
        spec=args.spec, estimate=args.estimate, episodes=args.episodes, steps=args.steps,
        seed=args.seed, abstraction=args.abstraction,
        robust=_robust(args),
    )  # fmt: skip
    outputs = {Path(args.out): dump_document(res.document)}
    if args.prism:
        smg, mdp = prism_paths(args.prism)
        outputs[smg], outputs[mdp] = res.smg_text, res.mdp_text
    if len(outputs) != len({p.resolve() for p in outputs}):
        raise ConfigError("prism", args.prism, "the PRISM files would overwrite --out")
    write_files(outputs, args.force)
    con = _console()
    doc = res.document
    src = doc["source"]
    title = f"shield lambda={doc['lambda']} spec {doc['spec']!r} " + (
        f"task {src['task']} ({src['kind']}{', estimated' if src['estimate'] else ''})"
        if src["task"]
        else f"from {src['from_prism']}"
    )
    proj = doc.get("projection")
    shown = [doc["states"][i] for i in proj.values()] if proj else doc["states"]
    if len(shown) <= 60:
        table = Table(title=title)
        for col in ("state", "value", "allowed", "strategy"):
            table.add_column(col)
        for name, st in zip(proj or [st["name"] for st in shown], shown, strict=True):
            table.add_row(name, f"{st['value']:.6g}", ", ".join(st["allowed"]),
                          str(st["strategy"]))  # fmt: skip
        con.print(table)
    else:
        con.print(title)
    win = sum(st["value"] == 1.0 for st in shown)
    product = f" (monitor product: {res.game.n_states} states)" if proj else ""
    con.print(f"{len(shown)} states, {win} winning, {len(res.game.prob)} rows{product}")
    if src["estimate"] and src["estimate"]["unexpected"]:
        con.print(
            f"[yellow]{len(src['estimate']['unexpected'])} simulated transitions outside the "
            "declared support were added: "
            + "; ".join(
                f"{s} --{m}--> {d} ({c}x)" for s, m, d, c in src["estimate"]["unexpected"][:5]
            )
        )
    con.print("wrote " + ", ".join(str(p) for p in outputs))
    return 0


def _robust(args: argparse.Namespace) -> Any:
    if not args.robust:
        return None
    from opsrl.envs.shield_workflow import parse_robust

    if not args.task:
        raise ConfigError("robust", args.robust, "needs --task (simulated transitions)")
    return parse_robust(args.robust, args.task)


def cmd_verify(args: argparse.Namespace) -> int:
    """``opsrl shield verify``: Storm and a re-solve against a shield file; 0 if all agree."""
    from rich.table import Table

    res = verify_file(args.shield, args.prism_mdp)
    con = _console()
    fail = res.game.label_mask(FAIL)
    safe = np.flatnonzero(~fail)
    table = Table(title=f'{args.shield}: Pmax [F "fail"] under the shield (Storm vs. ours)')
    for col in ("state", "value", "allowed", "ours", "Storm", "|diff|", "agree"):
        table.add_column(col)
    shown = (
        safe if len(safe) <= args.max_rows else safe[np.argsort(res.agree[safe])][: args.max_rows]
    )
    for s in shown:
        table.add_row(
            res.game.state_names[s], f"{res.shield.value[s]:.6g}",
            ", ".join(m for m, ok in zip(res.shield.mode_names, res.shield.allowed[s],
                                         strict=True) if ok),
            f"{res.ours_fail[s]:.12g}", f"{res.storm_fail[s]:.12g}",
            f"{abs(res.ours_fail[s] - res.storm_fail[s]):.1e}",
            "yes" if res.agree[s] else "[red]NO",
        )  # fmt: skip
    con.print(table)
    if len(shown) < len(safe):
        con.print(f"({len(safe) - len(shown)} more safe states not shown; disagreements first)")
    n_bad = int(np.sum(~res.agree))
    win = res.shield.value >= 1.0
    con.print(
        f"{len(safe)} safe states; max |diff| "
        f"{float(np.max(np.abs(res.storm_fail - res.ours_fail), initial=0)):.2e}; "
        f"{n_bad} disagreements; winning states with Pmax[F fail] > 0: "
        f"{int(np.sum(win & (res.storm_fail > 0)))}"
    )
    if not res.stored_ok:
        con.print("[red]stored values differ from a re-solve of the game")
    if not res.table_ok:
        con.print("[red]stored table differs from the lambda-shield of a re-solve of the game")
    if res.file_problem:
        con.print(f"[red]{res.file_problem}")
    con.print("[green]verified" if res.ok else "[red]verification FAILED")
    return 0 if res.ok else 1


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``shield synth`` / ``shield verify`` to the main CLI's sub-parsers."""
    p = subparsers.add_parser("shield", help="synthesize a safety shield, verify it with Storm")
    sub = p.add_subparsers(dest="shield_cmd", required=True)
    s = sub.add_parser("synth", help="solve the safety game, write the shield (JSON) and PRISM")
    s.add_argument("--task", choices=task_names(), help="synthesize for this task (default: none)")
    s.add_argument(
        "--from-prism",
        dest="from_prism",
        metavar="PATH",
        help='import a PRISM mdp (label "fail" marks failure) instead of a task (default: none)',
    )
    s.add_argument(
        "--lambda",
        dest="lam",
        type=float,
        default=1.0,
        help="allow a iff q(s,a) >= lambda * max q(s,.) (default: %(default)s)",
    )
    s.add_argument(
        "--kind",
        choices=("mdp", "game"),
        default=None,
        help="mdp or game: adversarial environment (default: mdp)",
    )
    s.add_argument(
        "--spec",
        default="G !fail",
        help="conjunction of 'G lit' and 'G (lit -> X lit)' (default: %(default)s)",
    )
    s.add_argument(
        "--estimate",
        action="store_true",
        help="estimate probabilities from simulated transitions of the task (default: off: the "
        "task's declared transitions)",
    )
    s.add_argument("--episodes", type=int, default=256,
                   help="parallel rollouts for --estimate (default: %(default)s)")  # fmt: skip
    s.add_argument("--steps", type=int, default=200,
                   help="decisions per rollout (--estimate) (default: %(default)s)")  # fmt: skip
    s.add_argument("--seed", type=int, default=0, help="seed of the simulations of --estimate "
                   "/ --robust (default: %(default)s)")  # fmt: skip
    s.add_argument(
        "--robust",
        metavar="NAME=LO:HI,...",
        help="robust shield: transitions pooled from simulations over these parameter ranges "
        "(corners included), nature adversarial, e.g. j2_scale=0.1:100,q_scale=0.1:100 "
        "(default: none)",
    )
    s.add_argument(
        "--abstraction",
        help="a named variant of the task's abstraction (stationkeep: od_timer, od_clock) "
        "(default: the task's)",
    )
    s.add_argument("--out", help="shield JSON to write (default: none)")
    s.add_argument(
        "--prism",
        metavar="BASE",
        help="also write BASE.smg.prism and BASE.mdp.prism (.prism suffix dropped) (default: none)",
    )
    s.add_argument("--force", action="store_true", help="replace existing outputs (default: off)")
    s.set_defaults(func=cmd_synth)
    v = sub.add_parser("verify", help="check a shield with Storm: Pmax [F fail] per state")
    v.add_argument("shield", help="shield JSON written by `opsrl shield synth`")
    v.add_argument(
        "--prism-mdp",
        dest="prism_mdp",
        metavar="PATH",
        help="have Storm read this restricted MDP (from synth --prism) instead (default: none: "
        "the shield's own)",
    )
    v.add_argument(
        "--max-rows",
        dest="max_rows",
        type=int,
        default=60,
        help="states listed in the printed table (default: %(default)s)",
    )
    v.set_defaults(func=cmd_verify)
    return p
