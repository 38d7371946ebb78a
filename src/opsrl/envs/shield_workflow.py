"""Shield files for tasks: synthesis from a task's safety model, and loading for a task.

The integration layer between the pure shield core (game, spec, PRISM, shield file) and the
tasks: :func:`synthesize_file` is ``opsrl shield synth`` without writing (a task's declared
safety MDP or game, optionally with probabilities estimated by simulation, or a user's PRISM
model); :func:`task_shield_from_file` is what ``opsrl train --shield-file`` and
``opsrl evaluate --shield-file`` run behind: the file's runtime table, refused with one
:class:`~opsrl.tasks.base.ConfigError` if it was made for another task or abstraction.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from opsrl.envs.shield_estimate import estimate_counts
from opsrl.envs.shielding import safety_model
from opsrl.shields.game import SafetySpec
from opsrl.shields.prism import PrismParseError, read_prism_file
from opsrl.shields.shieldfile import SynthResult, read_shield_file, synthesize_document
from opsrl.shields.synthesis import Shield, build_game, checked_spec, spec_labels, with_labels
from opsrl.tasks.base import ConfigError, get_task, task_names

__all__ = ["parse_robust", "robust_counts", "synthesize_file", "task_shield_from_file"]

ROBUST_ITERATIONS = 6
"""Rounds of shield-restricted re-estimation of a robust shield (see :func:`robust_counts`)."""


def parse_robust(text: str, task: str) -> dict[str, tuple[float, float]]:
    """``NAME=LO:HI,NAME=LO:HI`` -> {name: (lo, hi)}; ConfigError naming the bad piece."""
    from opsrl.tasks.base import parse_param

    out: dict[str, tuple[float, float]] = {}
    ptype = get_task(task).params_type
    for piece in (p for p in text.split(",") if p.strip()):
        name, _, rng = piece.partition("=")
        lo_s, sep, hi_s = rng.partition(":")
        if not sep:
            raise ConfigError("robust", piece, "expected NAME=LO:HI, e.g. j2_scale=0.1:100")
        name, lo = parse_param(f"{name}={lo_s}", ptype)
        _, hi = parse_param(f"{name}={hi_s}", ptype)
        if not (isinstance(lo, int | float) and isinstance(hi, int | float) and lo <= hi):
            raise ConfigError("robust", piece, "needs numbers LO <= HI")
        ptype.nominal().replace(**{name: lo}).replace(**{name: hi})  # range checks
        out[name] = (float(lo), float(hi))
    if not out:
        raise ConfigError("robust", text, "names no parameter range")
    return out


def robust_points(ranges: dict[str, tuple[float, float]], per_axis: int = 3) -> list[dict]:
    """Parameter points of a robust synthesis.

    ``per_axis`` values per range, both ends (so every corner) included; log-spaced for
    ranges spanning a factor 10 or more.
    """
    import itertools

    import numpy as np

    axes = []
    for name, (lo, hi) in ranges.items():
        log = lo > 0 and hi / lo >= 10
        vals = np.geomspace(lo, hi, per_axis) if log else np.linspace(lo, hi, per_axis)
        axes.append([(name, float(v)) for v in dict.fromkeys(vals.tolist())])
    return [dict(c) for c in itertools.product(*axes)]


def robust_counts(
    task: str,
    model: Any,
    points: list[dict],
    kind: str,
    lam: float,
    episodes: int,
    steps: int,
    seed: int,
) -> tuple[dict[tuple[int, int, int], int], list[dict[str, Any]]]:
    """Transition counts pooled over every parameter point, re-estimated behind the shield.

    Round 0 rolls out random modes behind the shield of the declared support alone; each
    round synthesises the game on the declared support plus every transition seen so far at
    any point (the union of supports: nature picks any of them) and rolls out behind that
    shield again, until no new transition appears or :data:`ROBUST_ITERATIONS` rounds. Counts
    only grow, so the winning region only shrinks. Behind the shield the hidden state (the
    true error the abstraction cannot see) is distributed as it is in shielded operation,
    which random-mode rollouts alone misrepresent. Returns (counts, per-round history).
    """
    from collections import Counter

    from opsrl.shields.synthesis import synthesize

    params0 = get_task(task).params_type.nominal()
    total: Counter[tuple[int, int, int]] = Counter()
    history = []
    shield, _, sol = synthesize(model, lam, kind)  # type: ignore[arg-type]
    for rnd in range(ROBUST_ITERATIONS):
        before = set(total)
        for i, pt in enumerate(points):
            total.update(estimate_counts(
                task, model, n_envs=episodes, n_steps=steps, seed=seed + 7919 * i,
                params=params0.replace(**pt), shield=shield,
            ))  # fmt: skip
        shield, _, sol = synthesize(model, lam, kind, dict(total))  # type: ignore[arg-type]
        new = set(total) - before
        history.append({"round": rnd, "new_transitions": len(new),
                        "winning": int((sol.value >= 1.0).sum())})  # fmt: skip
        if not new:
            break
    return dict(total), history


def synthesize_file(
    *,
    task: str | None = None,
    from_prism: str | os.PathLike[str] | None = None,
    lam: float = 1.0,
    kind: str | None = None,
    spec: str = "G !fail",
    estimate: bool = False,
    episodes: int = 256,
    steps: int = 200,
    seed: int = 0,
    robust: dict[str, tuple[float, float]] | None = None,
    abstraction: str | None = None,
) -> SynthResult:
    """Compute the shield document and both PRISM texts of a task or a PRISM file.

    ``kind``: ``"mdp"`` (default; the expert safety MDP, uniform over the declared successors
    or, with ``estimate``, frequencies of ``episodes`` x ``steps`` simulated random-mode
    transitions from seed ``seed``) or ``"game"`` (adversarial environment). ``from_prism``:
    a one-module PRISM ``mdp`` whose ``label "fail"`` marks failure. Writes nothing.

    ``robust`` ({parameter: (lo, hi)}): a robust shield; transitions are estimated at the
    points of :func:`robust_points` (corners included) behind the shield itself
    (:func:`robust_counts`) and pooled, and the game (default kind for robust) lets nature
    pick any successor seen at any point or declared. ``abstraction``: a named variant of the
    task's abstraction (stationkeeping: ``od_timer``, ``od_clock``), recorded in the file.
    """
    if isinstance(lam, bool) or not (isinstance(lam, int | float) and 0.0 <= lam <= 1.0):
        raise ConfigError("lambda", lam, "must lie in [0, 1]")
    parsed = checked_spec(spec)
    if (task is None) == (from_prism is None):
        raise ConfigError("task", task, "give exactly one of --task or --from-prism")
    if from_prism is not None:
        return _synthesize_prism(Path(from_prism), lam, spec, parsed, kind, estimate)
    assert task is not None
    return _synthesize_task(
        task, lam, spec, kind, estimate, episodes, steps, seed, robust, abstraction
    )


def _synthesize_prism(
    path: Path, lam: float, spec: str, parsed: SafetySpec, kind: str | None, estimate: bool
) -> SynthResult:
    """:func:`synthesize_file` from a PRISM file (its commands decide the game's players)."""
    if kind is not None:
        raise ConfigError(
            "kind",
            kind,
            "does not apply to --from-prism (the file's commands decide: "
            "several with the same action in a state are environment choices)",
        )
    if estimate:
        raise ConfigError("estimate", True, "needs --task (simulated transitions)")
    try:
        game, declared = read_prism_file(path)
    except OSError as e:
        raise ConfigError("from_prism", str(path), f"cannot read: {e.strerror}") from e
    except PrismParseError as e:
        raise ConfigError("from_prism", str(path), str(e)) from e
    for lab in spec_labels(parsed):
        if lab not in declared:
            why = f'declares no label "{lab}" (the spec {spec!r} needs it)'
            raise ConfigError("from_prism", str(path), why)
    source: dict[str, Any] = {
        "task": None, "kind": None, "from_prism": str(path), "estimate": None,
    }  # fmt: skip
    return synthesize_document(game, lam, spec, source)


def _synthesize_task(
    task: str,
    lam: float,
    spec: str,
    kind: str | None,
    estimate: bool,
    episodes: int,
    steps: int,
    seed: int,
    robust: dict[str, tuple[float, float]] | None,
    abstraction: str | None,
) -> SynthResult:
    """:func:`synthesize_file` from a registered task's safety model (MDP or game)."""
    if task not in task_names():
        raise ConfigError("task", task, f"choose one of {task_names()}")
    kind = kind or ("game" if robust else "mdp")
    if kind not in ("mdp", "game"):
        raise ConfigError("kind", kind, "must be 'mdp' or 'game'")
    for name, val in (("episodes", episodes), ("steps", steps)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise ConfigError(name, val, "must be a positive integer")
    model = variant_model(task, abstraction)
    counts = None
    rob: dict[str, Any] = {}
    if robust:
        points = robust_points(robust)
        counts, hist = robust_counts(task, model, points, kind, lam, episodes, steps, seed)
        rob = {"ranges": {k: list(v) for k, v in robust.items()}, "points": points,
               "rounds": hist}  # fmt: skip
    elif estimate:
        counts = estimate_counts(task, model, n_envs=episodes, n_steps=steps, seed=seed)
    build = build_game(model, kind, counts)  # type: ignore[arg-type]
    est = None
    if estimate or robust:
        est = {"episodes": episodes, "steps": steps, "seed": seed,
               "unexpected": [list(u) for u in build.unexpected], **rob}  # fmt: skip
    source = {"task": task, "kind": kind, "from_prism": None, "estimate": est}
    if abstraction is not None:
        source["abstraction"] = abstraction
    ab = model.abstraction
    return synthesize_document(
        with_labels(build.game, ab.labels()), lam, spec, source, ab,
        [ab.state_names[s] for s in model.nominal_states], model.reward_mode,
    )  # fmt: skip


def task_shield_from_file(path: str | os.PathLike[str], task: str) -> Shield:
    """The runtime shield of a shield file, for ``task``.

    Accepted: a file synthesised for ``task`` (any kind, lambda or spec), or one imported
    from PRISM whose states and modes are exactly the task's abstraction states and modes
    (e.g. a ``shield synth --prism`` export, edited and re-imported); it then classifies with
    the task's abstraction. Refused with a :class:`ConfigError` (field ``shield_file``):
    another task, another abstraction (variables, summary keys, thresholds, labels), other
    modes, other states.
    """
    sf = read_shield_file(path)
    where = str(path)
    variant = sf.source.get("abstraction")
    model = variant_model(task, variant if isinstance(variant, str) else None)
    ab, modes = model.abstraction, tuple(get_task(task).mode_names)
    src_task = sf.source.get("task")
    if src_task is not None and src_task != task:
        raise ConfigError("shield_file", where, f"was made for task {src_task!r}, not {task!r}")
    if sf.shield.mode_names != modes:
        raise ConfigError(
            "shield_file", where, f"has modes {list(sf.shield.mode_names)}; task {task!r} has "
            f"{list(modes)}",
        )  # fmt: skip
    file_ab = sf.shield.abstraction
    if file_ab is not None and file_ab != ab:
        raise ConfigError("shield_file", where, _abstraction_difference(file_ab, ab, task))
    if sf.state_names != ab.state_names:
        raise ConfigError(
            "shield_file", where, f"its states {list(sf.state_names)[:6]}... are not task "
            f"{task!r}'s abstraction states {list(ab.state_names)[:6]}...",
        )  # fmt: skip
    shield = sf.runtime_shield()
    return shield if file_ab is not None else dataclasses.replace(shield, abstraction=ab)


def variant_model(task: str, abstraction: str | None) -> Any:
    """The task's safety model, or its named abstraction variant (ConfigError if unknown)."""
    if abstraction is None:
        return safety_model(task)
    from opsrl.tasks.base import load_object

    t = get_task(task)
    f = t.safety_model_factory
    if f is None:
        raise ConfigError("task", task, "declares no safety model (no shield)")
    factory: Any = load_object(f) if isinstance(f, str) else f
    try:
        return factory(None, abstraction=abstraction)
    except (TypeError, ValueError) as e:
        raise ConfigError("abstraction", abstraction, f"not an abstraction of {task!r}: {e}") from e


def _abstraction_difference(got: Any, want: Any, task: str) -> str:
    names = [v.name for v in want.variables]
    if [v.name for v in got.variables] != names:
        return (
            f"its abstraction has variables {[v.name for v in got.variables]}; the abstraction "
            f"of task {task!r} has {names}"
        )
    for g, w in zip(got.variables, want.variables, strict=True):
        for field in ("key", "thresholds", "labels", "failure"):
            if getattr(g, field) != getattr(w, field):
                return (
                    f"its variable {g.name!r} has {field} {_show(getattr(g, field))!r}; the "
                    f"abstraction of task {task!r} has {_show(getattr(w, field))!r}"
                )
    return f"its abstraction differs from the abstraction of task {task!r}"


def _show(x: Any) -> Any:
    return sorted(x) if isinstance(x, frozenset) else list(x) if isinstance(x, tuple) else x
