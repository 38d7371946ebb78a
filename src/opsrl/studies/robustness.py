"""Robustness to mismodelled parameters (paper Sec. V.C, Table 5, Figs. 12-13).

Each agent (the GA timeline, PPO, shielded PPO, the heuristic; optionally any agent behind a
shield file, e.g. a robust shield from ``opsrl shield synth --robust``) runs the demonstration
IC at every point of the Table 5 grid, ``samples`` noise seeds per point (paper: 3): one study
job per (agent, point), :mod:`opsrl.studies.runner`. Stationkeeping varies ``j2_scale`` and
``q_scale`` over 0.1x-100x on a log grid; LEO varies ``mass_kg`` over 200-400 kg and ``load_w``
over 3-7 W. Per agent, scikit-learn's :class:`~sklearn.gaussian_process.GaussianProcessRegressor`
(constant x RBF + white noise, on log10 axes for the log grid, each axis scaled to [0, 1]) is
fitted to all samples and predicts the mean reward on a 41 x 41 grid: the contour plots.

Reported per agent: its nominal reward (the GP mean at the nominal parameters), the share of
the fine grid where the GP mean keeps 90 % of it (``mean >= nominal - 0.1 |nominal|``), and the
share of grid points where at least one sample failed, with the overall failure rate.

The agents come from a compare directory (``agents_from``, :mod:`opsrl.studies.compare`) or are
trained here (into ``out/agents``) with the compare's parts at the preset's budget.

**LEO on Basilisk** (the surrogate's gap, issue 13): with ``basilisk_grid`` (``coarse``: mass
200/300/400 kg x load 3/5/7 W; ``corners``: Table 5's four corners and the nominal 330 kg,
5 W; the ``paper`` preset runs ``coarse``) every agent also runs on the Basilisk backend at
those points, ``basilisk_samples`` episodes each (default 1: from the demonstration IC the LEO
task has no noise, so a deterministic agent's episodes are identical), one study job per
(agent, point) with one simulation per job. The surrogate runs the same agent at the same
points with the same seeds, and the report gives per point and agent both mean rewards and
their difference (Basilisk minus surrogate): ``table5.md`` (second table) and
``fig12_basilisk.png``. About 7.7 s of CPU per 540-decision Basilisk episode on an idle core
(README, Benchmarks), so the coarse grid's 36 episodes are ~5 min of process time (measured:
861 s under a load average of ~9 on 2 cores; README, Studies).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.errors import ConfigError
from opsrl.results.base import plain
from opsrl.results.studies import (
    ROBUSTNESS_SCHEMA,
    BackendAgent,
    BackendCell,
    BackendPoint,
    BasiliskComparison,
    JobWall,
    RobustAgent,
    RobustnessResult,
)
from opsrl.studies.runner import Job, run_study
from opsrl.tasks.base import EVAL_SEED, RobustnessAxis, get_task

SCHEMA = ROBUSTNESS_SCHEMA
JOB_FN = "opsrl.studies.robustness:evaluate_point"
AGENTS = ("heuristic", "GA timeline", "PPO", "shielded PPO")


@dataclass(frozen=True)
class Preset:
    """Budget of a robustness study."""

    points: int
    """Grid points per parameter (both ends included)."""
    samples: int = 3
    """Noise seeds per grid point (paper: 3)."""
    ppo_timesteps: int = 300_000
    """Decisions per PPO run when the agents are trained here."""
    ga_generations: int = 60
    """GA generations when the timeline is optimised here."""
    basilisk_grid: str | None = None
    """Points re-evaluated on Basilisk (a key of the task's ``presets.process_grids``; tasks
    without a process backend ignore it)."""
    basilisk_samples: int = 1
    """Episodes per agent and point on Basilisk (and on the surrogate beside it)."""


PRESETS = {
    "quick": Preset(points=4, samples=3, ppo_timesteps=300_000, ga_generations=60),
    "paper": Preset(
        points=7, samples=3, ppo_timesteps=1_000_000, ga_generations=300, basilisk_grid="coarse"
    ),
}


def grid_axes(task: str) -> tuple[RobustnessAxis, ...]:
    """The Table 5 axes ``task`` declares (``Task.presets.robustness_axes``); ConfigError else."""
    ax = get_task(task).study_presets().robustness_axes
    if not ax:
        raise ConfigError("task", task, "declares no robustness grid (presets.robustness_axes)")
    return ax


def grid(task: str, points: int) -> list[dict[str, float]]:
    """The Table 5 grid of ``task``: ``points`` per axis (log-spaced on log axes)."""
    values = []
    for name, lo, hi, log, _ in grid_axes(task):
        vals = np.geomspace(lo, hi, points) if log else np.linspace(lo, hi, points)
        values.append([(name, float(round(v, 6))) for v in vals])
    return [dict(c) for c in itertools.product(*values)]


def evaluate_point(cfg: dict[str, Any]) -> dict[str, Any]:
    """Study job: one agent on the demonstration IC at one parameter point.

    ``cfg``: ``spec`` (agent, :func:`opsrl.studies.compare.agent_specs`; ``shield_file``
    optional), ``task``, ``params`` (task-parameter overrides), ``samples``, ``backend``
    (optional; default the task's, e.g. ``"basilisk"``: one simulation in this process).
    """
    from opsrl.agents.evaluate import evaluate
    from opsrl.studies.compare import make_policy

    spec = dict(cfg["spec"])
    shield_file = spec.pop("shield_file", None)
    if shield_file:
        spec["shield"] = False
    policy, obs_model, shield = make_policy(spec, cfg["task"])
    if shield_file:
        from opsrl.envs.shield_workflow import task_shield_from_file

        shield = task_shield_from_file(shield_file, cfg["task"])
    res = evaluate(
        policy, cfg["task"], episodes=int(cfg["samples"]), ic="demo", obs_model=obs_model,
        seed=EVAL_SEED, task_params=dict(cfg["params"]), shield=shield,
        backend=cfg.get("backend"),
    )  # fmt: skip
    return {"returns": res.returns, "failures": res.failures, "mean": res.mean,
            "failure_rate": res.failure_rate}  # fmt: skip


def _features(task: str, pts: np.ndarray) -> np.ndarray:
    cols = []
    for i, (_, lo, hi, log, _) in enumerate(grid_axes(task)):
        x = pts[:, i]
        cols.append((np.log10(x) - np.log10(lo)) / (np.log10(hi) - np.log10(lo)) if log
                    else (x - lo) / (hi - lo))  # fmt: skip
    return np.stack(cols, axis=1)


def fit_gp(task: str, pts: np.ndarray, y: np.ndarray, fine: int = 41) -> dict[str, Any]:
    """GP mean reward on a ``fine`` x ``fine`` grid and at the nominal point."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(0.3, (0.05, 10.0)) + WhiteKernel(
        1e-3, (1e-8, 1.0)
    )
    gp = GaussianProcessRegressor(kernel, normalize_y=True, random_state=0, n_restarts_optimizer=2)
    gp.fit(_features(task, pts), y)
    ax = grid_axes(task)
    lines = [np.geomspace(lo, hi, fine) if log else np.linspace(lo, hi, fine)
             for _, lo, hi, log, _ in ax]  # fmt: skip
    gx, gy = np.meshgrid(*lines, indexing="ij")
    flat = np.stack([gx.ravel(), gy.ravel()], axis=1)
    mean = gp.predict(_features(task, flat)).reshape(gx.shape)
    nominal_pt = np.array([[a.nominal for a in ax]])
    nominal = float(gp.predict(_features(task, nominal_pt))[0])
    return {"axes": [a.tolist() for a in lines], "mean": mean.tolist(), "nominal": nominal,
            "kernel": str(gp.kernel_)}  # fmt: skip


def summarise(task: str, points: list[dict[str, float]], res: dict[str, Any]) -> RobustAgent:
    """Per agent: GP fit, 90 %-of-nominal share, failing share (see the module doc)."""
    names = [a.name for a in grid_axes(task)]
    pts = np.array([[p[n] for n in names] for p in points], float)
    xs = np.repeat(pts, [len(r["returns"]) for r in res["per_point"]], axis=0)
    y = np.concatenate([r["returns"] for r in res["per_point"]])
    gp = fit_gp(task, xs, y)
    m = np.array(gp["mean"])
    nom = gp["nominal"]
    keep = float(np.mean(m >= nom - 0.1 * abs(nom)))
    fail_pt = [r["failure_rate"] for r in res["per_point"]]
    return RobustAgent(
        nominal_reward=nom, share_keep90=keep,
        share_failing_points=float(np.mean([f > 0 for f in fail_pt])),
        failure_rate=float(np.mean(fail_pt)), gp=gp,
        points=[{**p, "mean": r["mean"], "failure_rate": r["failure_rate"]}
                for p, r in zip(points, res["per_point"], strict=True)],
    )  # fmt: skip


def plot(task: str, agents: dict[str, RobustAgent], path: Path) -> None:
    """Figs. 12-13: GP mean-reward contours per agent, samples' points marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [a.name for a in grid_axes(task)]
    logs = [a.log for a in grid_axes(task)]
    fig, axes = plt.subplots(1, len(agents), figsize=(4 * len(agents), 3.6), squeeze=False)
    for ax, (agent, d) in zip(axes[0], agents.items(), strict=True):
        gx, gy = d.gp["axes"]
        cs = ax.contourf(gx, gy, np.array(d.gp["mean"]).T, levels=12, cmap="viridis")
        fig.colorbar(cs, ax=ax)
        px = [p[names[0]] for p in d.points]
        py = [p[names[1]] for p in d.points]
        ax.scatter(px, py, c=["r" if p["failure_rate"] > 0 else "w" for p in d.points],
                   s=10, edgecolors="k", linewidths=0.3)  # fmt: skip
        ax.set_xscale("log" if logs[0] else "linear")
        ax.set_yscale("log" if logs[1] else "linear")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title(f"{agent}\n90 %: {d.share_keep90:.0%}, failing: "
                     f"{d.share_failing_points:.0%}", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def agent_specs_for(
    task: str, pr: Preset, out: Path, agents_from: Path | None, progress: bool
) -> dict[str, dict[str, Any]]:
    """The agents' plain-data specs; trains them into ``out/agents`` unless ``agents_from``."""
    from opsrl.studies import compare as cmp

    if agents_from is not None:
        return {k: v for k, v in cmp.agent_specs(Path(agents_from), task).items() if k in AGENTS}
    from opsrl.agents.timeline_ga import GAConfig, run_ga
    from opsrl.config import TrainConfig

    home = out / "agents"
    home.mkdir(parents=True, exist_ok=True)
    for name, shield in (("ppo", False), ("shielded_ppo", True)):
        cfg = TrainConfig(task=task, timesteps=pr.ppo_timesteps, seed=0, shield=shield)
        cmp._train_part(home, name, cfg, progress, lambda _m: None)
    ga_cfg = GAConfig(task=task, generations=pr.ga_generations, seed=0)
    if not (home / "ga" / "timeline.json").exists():
        resume = (home / "ga" / "ga_state.json").exists()
        run_ga(ga_cfg, home / "ga", resume=resume, force=not resume)
    return {k: v for k, v in cmp.agent_specs(home, task).items() if k in AGENTS}


def signed(x: float) -> str:
    """``x`` to 4 decimals with its sign; ``0.0000`` when it rounds to zero (no ``-0.0000``)."""
    return "0.0000" if round(x, 4) == 0 else f"{x:+.4f}"


def basilisk_points(task: str, name: str | None) -> tuple[dict[str, float], ...]:
    """The Basilisk grid ``name`` of ``task`` (empty for ``None`` / ``"none"``)."""
    if name is None or name == "none":
        return ()
    grids = _process_grids(task)
    if not grids:
        raise ConfigError("basilisk_grid", name, f"task {task!r} has no Basilisk backend "
                          "(no process backend with presets.process_grids)")  # fmt: skip
    if name not in grids:
        raise ConfigError("basilisk_grid", name, f"choose one of {sorted(grids)} or none")
    return grids[name]


def _process_grids(task: str) -> Mapping[str, tuple[dict[str, float], ...]]:
    t = get_task(task)
    return t.presets.process_grids if t.presets is not None and t.process_backends else {}


def robustness(
    task: str,
    preset: str | Preset,
    out: Path,
    *,
    agents_from: Path | None = None,
    specs: dict[str, dict[str, Any]] | None = None,
    extra_specs: dict[str, dict[str, Any]] | None = None,
    basilisk_grid: str | None = None,
    task_params: dict[str, Any] | None = None,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> RobustnessResult:
    """Run (or resume) the study into ``out``: results.json, table5.md, fig12.png.

    ``specs`` replaces the four agents (plain-data specs as in
    :func:`opsrl.studies.compare.agent_specs`); ``extra_specs`` adds agents, e.g. one behind a
    robust shield file (``{"kind": ..., "arg": ..., "shield_file": PATH}``).
    ``basilisk_grid``: the Basilisk re-evaluation's points (module doc); ``None`` takes the
    preset's (tasks without a Basilisk backend then skip it), ``"none"`` turns it off; it adds
    ``fig12_basilisk.png`` and the ``basilisk`` entry of results.json. ``task_params``: task
    parameters fixed at every point (the grid's own parameters override them).
    """
    if isinstance(preset, str) and preset not in PRESETS:
        raise ConfigError("preset", preset, f"choose one of {sorted(PRESETS)}")
    pr = PRESETS[preset] if isinstance(preset, str) else preset
    if basilisk_grid is None:
        bsk_name = pr.basilisk_grid if _process_grids(task) else None
    else:
        bsk_name = None if basilisk_grid == "none" else basilisk_grid
    bsk_points = basilisk_points(task, bsk_name)
    out = Path(out)
    points = grid(task, pr.points)
    if specs is None:
        specs = agent_specs_for(task, pr, out, agents_from, progress)
    specs = {**specs, **(extra_specs or {})}
    base = dict(task_params or {})

    def job(spec: dict[str, Any], p: dict[str, float], samples: int, **kw: Any) -> Job:
        params = {**base, **p} if base else dict(p)
        return Job(JOB_FN, {"spec": spec, "task": task, "params": params, "samples": samples,
                            **kw})  # fmt: skip

    jobs = {(a, i): job(s, p, pr.samples) for a, s in specs.items() for i, p in enumerate(points)}
    run: dict[str, Any] = {"backend": backend, "address": address, "workers": workers,
                           "progress": progress}  # fmt: skip
    res = run_study(jobs.values(), out, **run)
    res.raise_if_failed()
    agents = {
        a: summarise(task, points, {"per_point": [res.results[jobs[a, i].id]
                                                  for i in range(len(points))]})
        for a in specs
    }  # fmt: skip
    walls = [r["wall_s"] for r in res.results.values()]
    results = RobustnessResult(
        schema=SCHEMA,
        task=task,
        preset=preset if isinstance(preset, str) else "custom",
        preset_values=plain(asdict(pr)),
        agents=agents,
        job_wall_s=JobWall(float(np.mean(walls)), float(np.sum(walls))),
        task_params=base if task_params else None,
    )
    _write(out, results)
    if bsk_points:
        n = pr.basilisk_samples
        process = sorted(get_task(task).process_backends)[0]  # the task's Basilisk
        pairs = {
            (a, i): (job(s, p, n), job(s, p, n, backend=process))
            for a, s in specs.items()
            for i, p in enumerate(bsk_points)
        }
        bres = run_study([j for pair in pairs.values() for j in pair], out, **run)
        bres.raise_if_failed()
        bsk = compare_backends(
            bsk_name or "", n, bsk_points, list(specs),
            {k: (bres.results[s.id], bres.results[b.id]) for k, (s, b) in pairs.items()},
        )  # fmt: skip
        bw = [bres.results[b.id]["wall_s"] for _, b in pairs.values()]
        wall = JobWall(float(np.mean(bw)), float(sum(bw)))
        results = dataclasses.replace(results, basilisk=dataclasses.replace(bsk, job_wall_s=wall))
        _write(out, results)
    return results


def _write(out: Path, results: RobustnessResult) -> None:
    (out / "results.json").write_text(json.dumps(results.to_json(), indent=1))
    (out / "table5.md").write_text(markdown(results))
    plot(results.task, results.agents, out / "fig12.png")
    if results.basilisk is not None:
        plot_backends(results.basilisk, out / "fig12_basilisk.png")


def compare_backends(
    name: str,
    samples: int,
    points: tuple[dict[str, float], ...],
    agents: list[str],
    res: dict[tuple[str, int], tuple[dict[str, Any], dict[str, Any]]],
) -> BasiliskComparison:
    """Per point and agent: surrogate and Basilisk mean reward and their difference.

    ``res[(agent, point index)]`` = (surrogate job result, Basilisk job result), both run with
    the same seeds (:data:`EVAL_SEED` + i). ``diff`` = Basilisk - surrogate (episode reward,
    paper Eq. 18); per agent the mean and largest absolute difference over the points.
    """
    rows: list[BackendPoint] = []
    for i, p in enumerate(points):
        cell = {}
        for a in agents:
            s, b = res[a, i]
            cell[a] = BackendCell(surrogate=s["mean"], basilisk=b["mean"],
                                  diff=b["mean"] - s["mean"],
                                  surrogate_failure_rate=s["failure_rate"],
                                  basilisk_failure_rate=b["failure_rate"],
                                  basilisk_wall_s=b["wall_s"])  # fmt: skip
        rows.append(BackendPoint(dict(p), cell))
    per: dict[str, BackendAgent] = {}
    for a in agents:
        d = np.array([r.agents[a].diff for r in rows])
        k = int(np.argmax(np.abs(d)))
        per[a] = BackendAgent(float(np.mean(np.abs(d))), float(abs(d[k])), dict(rows[k].params))
    return BasiliskComparison(name, samples, rows, per)


def plot_backends(bsk: BasiliskComparison, path: Path) -> None:
    """Basilisk - surrogate mean reward per point, one panel per agent (values written)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = bsk.points
    agents = list(bsk.agents)
    names = bsk.param_names
    vmax = max(1e-4, max(abs(r.agents[a].diff) for r in rows for a in agents))
    fig, axes = plt.subplots(1, len(agents), figsize=(3.8 * len(agents), 3.6), squeeze=False)
    for ax, a in zip(axes[0], agents, strict=True):
        x = [r.params[names[0]] for r in rows]
        y = [r.params[names[1]] for r in rows]
        d = [r.agents[a].diff for r in rows]
        # colour range 1.6x the largest gap: the darkest squares stay readable
        sc = ax.scatter(x, y, c=d, cmap="RdBu", vmin=-1.6 * vmax, vmax=1.6 * vmax, s=1500,
                        marker="s", edgecolors="k", linewidths=0.5)  # fmt: skip
        for r, xi, yi, di in zip(rows, x, y, d, strict=True):
            fail = " F" if r.agents[a].failed else ""
            ax.annotate(f"{signed(di)}{fail}", (xi, yi), ha="center", va="center", fontsize=6.5)
        fig.colorbar(sc, ax=ax, label="Basilisk - surrogate")
        pad = [0.2 * (max(v) - min(v) or 1.0) for v in (x, y)]
        ax.set_xlim(min(x) - pad[0], max(x) + pad[0])
        ax.set_ylim(min(y) - pad[1], max(y) + pad[1])
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title(f"{a}\nmax |diff| {bsk.agents[a].max_abs_diff:.4f}", fontsize=9)
    fig.suptitle(f"Basilisk vs surrogate, mean demo-IC reward ({bsk.grid} grid, "
                 f"{bsk.samples} episode(s) per point; F: a failure)", fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(results: RobustnessResult) -> str:
    """Table 5's summary per agent, then the Basilisk comparison per point (when run).

    Per agent: nominal reward, share keeping 90 % of it, failing share, failure rate; per
    Basilisk point and agent: surrogate / Basilisk mean reward (Basilisk - surrogate).
    """
    lines = ["| agent | nominal reward (GP) | grid keeping 90 % | grid points failing | "
             "failure rate |", "|---|---|---|---|---|"]  # fmt: skip
    for a, d in results.agents.items():
        lines.append(f"| {a} | {d.nominal_reward:.4f} | {d.share_keep90:.0%} | "
                     f"{d.share_failing_points:.0%} | {d.failure_rate:.1%} |")  # fmt: skip
    bsk = results.basilisk
    if bsk:
        agents = list(bsk.agents)
        names = bsk.param_names
        lines += ["", f"Surrogate / Basilisk mean reward (Basilisk - surrogate) on the "
                  f"{bsk.grid} grid, {bsk.samples} episode(s) per point:", "",
                  "| " + " | ".join(names + agents) + " |",
                  "|" + "---|" * (len(names) + len(agents))]  # fmt: skip
        for r in bsk.points:
            cells = [f"{r.params[n]:g}" for n in names]
            for a in agents:
                c = r.agents[a]
                cells.append(f"{c.surrogate:.4f} / {c.basilisk:.4f} ({signed(c.diff)})")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("| max abs diff | " + " | " * (len(names) - 1)
                     + " | ".join(f"{bsk.agents[a].max_abs_diff:.4f}" for a in agents)
                     + " |")  # fmt: skip
    return "\n".join(lines) + "\n"
