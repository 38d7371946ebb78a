"""Hyperparameter sensitivity (paper Sec. V.A, Table 3, Figs. 10-11).

One hyperparameter at a time is moved over its Table 3 range while the others stay at the
baseline (gamma 0.99, n_steps 64, clip 0.3, entropy 0.1); every value is trained over several
seeds (one study job each, :mod:`opsrl.studies.runner`) and the final policy evaluated on 100
random ICs (seeds 1000, ...). Per value: mean and 1 sigma (over seeds) of the evaluated mean
reward; per hyperparameter: a least-squares line (``scipy.stats.linregress``, slope and r^2)
through all (value, seed reward) points, as the paper's Figs. 10-11 draw.

The trainer is a job parameter: ``trainer: jax`` (:mod:`opsrl.agents.jax_ppo`, the study's
default) or ``trainer: sb3`` (:func:`opsrl.agents.ppo.train`; a job record without the key).
With ``jax`` the pending jobs that share array shapes (every field but gamma, clip range,
entropy and the other :data:`~opsrl.agents.jax_ppo.HYPER_FIELDS`, and the seed: here one
group per ``n_steps``) train as one vectorised program, one runner job
(:func:`train_and_evaluate_batch`); when it returns, each of its (config, seed) jobs is
recorded atomically under ``jobs/<id>.json`` as if it had run alone, so the tables, the job
files and resuming are the same as with ``sb3`` (a member of a batch trains as its config
alone would, to float32 rounding: tested in tests/agents/test_jax_ppo.py). A batch's own
record is ``jobs/<batch id>.json``; its run directory ``runs/<batch id>/`` holds one
``member_<k>/`` (or ``seed_<s>/``) per job.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.errors import ConfigError
from opsrl.results.base import plain
from opsrl.results.studies import (
    SENSITIVITY_SCHEMA,
    HyperparameterResult,
    JobWall,
    LinearFit,
    SensitivityResult,
    SensitivityValue,
)
from opsrl.studies.runner import Job, load_results, record_result, run_study
from opsrl.tasks.base import EVAL_SEED

SCHEMA = SENSITIVITY_SCHEMA
JOB_FN = "opsrl.studies.sensitivity:train_and_evaluate"
BATCH_FN = "opsrl.studies.sensitivity:train_and_evaluate_batch"
TRAINERS = ("sb3", "jax")

# Table 3 ranges, with the baseline inside each grid.
PAPER_GRID: dict[str, tuple[float, ...]] = {
    "gamma": (0.9, 0.925, 0.95, 0.975, 0.99, 1.0),
    "n_steps": (32, 64, 100, 140, 180, 240),
    "clip_range": (0.1, 0.15, 0.2, 0.25, 0.3),
    "ent_coef": (0.0, 0.05, 0.1, 0.2, 0.3),
}
QUICK_GRID: dict[str, tuple[float, ...]] = {
    "gamma": (0.9, 0.99, 1.0),
    "n_steps": (32, 64, 240),
    "clip_range": (0.1, 0.3),
    "ent_coef": (0.0, 0.1, 0.3),
}


@dataclass(frozen=True)
class Preset:
    """Budget of a sensitivity study."""

    timesteps: int
    """Decisions per training run."""
    seeds: int
    """Training seeds per grid value (paper: 'multiple')."""
    episodes: int = 100
    """Evaluation episodes (random ICs) per trained policy."""
    grid: tuple[tuple[str, tuple[float, ...]], ...] = tuple(QUICK_GRID.items())
    """(hyperparameter, values) pairs; one at a time around the baseline."""


PRESETS = {
    "quick": Preset(50_000, 2, 100, tuple(QUICK_GRID.items())),
    "paper": Preset(1_000_000, 3, 100, tuple(PAPER_GRID.items())),
}


def _evaluate(policy: Any, tc: Any, episodes: int) -> Any:
    from opsrl.agents.evaluate import evaluate

    return evaluate(policy, tc.task, episodes=episodes, ic="random", obs_model=tc.obs_model,
                    seed=EVAL_SEED)  # fmt: skip


def train_and_evaluate(cfg: dict[str, Any]) -> dict[str, Any]:
    """Study job: train one configuration, evaluate it on random ICs; plain-data result.

    ``cfg`` holds ``trainer`` (``sb3`` or ``jax``), ``train`` (TrainConfig fields),
    ``run_dir`` and ``episodes``. Returns the evaluated mean / std / failure rate and the
    training summary.
    """
    from opsrl.config import from_dict

    trainer = cfg.get("trainer", "sb3")
    if trainer not in TRAINERS:
        raise ConfigError("trainer", trainer, f"choose one of {list(TRAINERS)}")
    tc = from_dict(cfg["train"], source="sensitivity job")
    run_dir = Path(cfg["run_dir"])
    from opsrl.agents import trainers

    summary = trainers.train(tc.replace(trainer=trainer), run_dir, force=True, progress=False)
    policy = trainers.load_run(run_dir).policy
    res = _evaluate(policy, tc, int(cfg["episodes"]))
    return {
        "mean": res.mean,
        "std": res.std,
        "failure_rate": res.failure_rate,
        "train_wall_s": summary["wall_s"],
        "timesteps": summary["num_timesteps"],
    }


def train_and_evaluate_batch(cfg: dict[str, Any]) -> dict[str, Any]:
    """Study job: train the jobs of ``cfg["members"]`` as one jax program, evaluate each.

    ``cfg`` holds ``members`` (a list of ``{"id": job id, "train": TrainConfig fields}``,
    configs that :func:`opsrl.agents.jax_ppo.check_members` accepts), ``run_dir`` and
    ``episodes``. Returns ``{"members": {job id: the result train_and_evaluate would give},
    ...}``; each member's ``train_wall_s`` is its share of the program's wall time.
    """
    from opsrl.agents import jax_ppo, trainers
    from opsrl.config import from_dict

    configs = [from_dict(m["train"], source="sensitivity job") for m in cfg["members"]]
    run_dir = Path(cfg["run_dir"])
    summary = jax_ppo.train_members(configs, run_dir, force=True, progress=False)
    out = {}
    for m, tc, rel in zip(cfg["members"], configs, jax_ppo.member_dirs(configs), strict=True):
        policy = trainers.load_run(run_dir / rel if rel else run_dir).policy
        res = _evaluate(policy, tc, int(cfg["episodes"]))
        out[m["id"]] = {
            "mean": res.mean,
            "std": res.std,
            "failure_rate": res.failure_rate,
            "train_wall_s": summary["wall_s"] / len(configs),
            "timesteps": summary["num_timesteps"],
        }
    return {"members": out, "train_wall_s": summary["wall_s"],
            "compile_s": summary["timing"]["compile_s"], "members_n": len(configs)}  # fmt: skip


def batch_jobs(rows: list[tuple[str, Any, Job]], out: Path) -> list[tuple[Job, list[Job]]]:
    """The jax batches of ``rows``' jobs that have no result yet under ``out/jobs``.

    One batch per group of configs that differ only in :data:`HYPER_FIELDS` and the seed
    (here: per ``n_steps``), members in the rows' order, duplicates once. Returns
    (batch job, its member jobs).
    """
    from opsrl.agents.jax_ppo import HYPER_FIELDS, SHAPE_FIELDS

    unique = {j.id: j for _, _, j in rows}
    done = load_results(out, unique.values())
    groups: dict[str, list[Job]] = {}
    for jid, job in unique.items():
        if jid in done:
            continue
        t = job.config["train"]
        key = {k: v for k, v in t.items() if k not in HYPER_FIELDS and k != "seed"}
        groups.setdefault(json.dumps(key, sort_keys=True, default=str), []).append(job)
    batches = []
    for members in groups.values():
        conf: dict[str, Any] = {
            "trainer": "jax",
            "members": [{"id": j.id, "train": j.config["train"]} for j in members],
            "episodes": members[0].config["episodes"],
            "shape": {k: members[0].config["train"][k] for k in SHAPE_FIELDS},
        }
        run_dir = str(out / "runs" / Job(BATCH_FN, conf).id)
        batches.append((Job(BATCH_FN, conf, context={"run_dir": run_dir}), members))
    return batches


def _run_batched(
    rows: list[tuple[str, Any, Job]], out: Path, **kw: Any
) -> tuple[dict[str, Any], list[str]]:
    """Run the pending jax batches; record each member as a job; (results, failed ids)."""
    batches = batch_jobs(rows, out)
    res = run_study([b for b, _ in batches], out, **kw)
    failed: list[str] = []
    for batch, members in batches:
        if batch.id not in res.results:
            failed += [j.id for j in members]
            continue
        got, wall = res.results[batch.id]["members"], res.results[batch.id]["wall_s"]
        for j in members:  # wall_s: the member's share of the batch job's
            record_result(out, j, {**got[j.id], "batch": batch.id, "wall_s": wall / len(members)})
    return load_results(out, [j for _, _, j in rows]), failed


def jobs_for(task: str, pr: Preset, out: Path, trainer: str = "sb3") -> list[tuple[str, Any, Job]]:
    """(hyperparameter, value, job) of the grid: one job per value and seed."""
    from opsrl.config import TrainConfig

    base = TrainConfig(task=task, timesteps=pr.timesteps)
    rows = []
    for name, values in pr.grid:
        if not hasattr(base, name):
            raise ConfigError("grid", name, "not a TrainConfig field")
        for v in values:
            for seed in range(pr.seeds):
                tc = base.replace(**{name: type(getattr(base, name))(v), "seed": seed},
                                  trainer=trainer)  # fmt: skip
                conf = {"trainer": trainer, "train": tc.to_dict(), "episodes": pr.episodes}
                probe = Job(JOB_FN, conf)  # the run directory is no part of the job's id
                rows.append((name, v, Job(JOB_FN, conf, {"run_dir": str(out / "runs" / probe.id)})))
    return rows


def summarise(
    rows: list[tuple[str, Any, Job]], results: dict[str, Any]
) -> dict[str, HyperparameterResult]:
    """Per hyperparameter: per-value mean / 1 sigma over seeds and the linear fit."""
    from scipy.stats import linregress

    out: dict[str, HyperparameterResult] = {}
    for name in dict.fromkeys(r[0] for r in rows):
        pts = [(v, results[j.id]["mean"]) for n, v, j in rows if n == name and j.id in results]
        values = sorted({v for v, _ in pts})
        per = []
        for v in values:
            at = [y for x, y in pts if x == v]
            per.append(SensitivityValue(v, float(np.mean(at)), float(np.std(at)), len(at)))
        fit = LinearFit()
        xs, ys = np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)
        if len(set(xs)) >= 2:
            lr = linregress(xs, ys)
            r2 = float(lr.rvalue**2) if math.isfinite(lr.rvalue) else 0.0
            fit = LinearFit(float(lr.slope), float(lr.intercept), r2)
        out[name] = HyperparameterResult(per, fit)
    return out


def plot(summary: dict[str, HyperparameterResult], task: str, path: Path) -> None:
    """Figs. 10-11's layout: one panel per hyperparameter, dots = mean, band = 1 sigma, fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        per = summary[name].values
        x = np.array([p.value for p in per], float)
        m = np.array([p.mean for p in per])
        s = np.array([p.std for p in per])
        ax.fill_between(x, m - s, m + s, alpha=0.3)
        ax.plot(x, m, "o")
        fit = summary[name].fit
        if fit.slope is not None and fit.intercept is not None and fit.r2 is not None:
            ax.plot(x, fit.intercept + fit.slope * x, "--",
                    label=f"slope {fit.slope:.3g}, r$^2$ {fit.r2:.2f}")  # fmt: skip
            ax.legend(fontsize=7)
        ax.set_xlabel(name)
        ax.set_ylabel("evaluated reward")
    fig.suptitle(f"{task}: PPO reward vs hyperparameters (Table 3 grid)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(summary: dict[str, HyperparameterResult]) -> str:
    """Table: hyperparameter, value, mean +/- 1 sigma; slope and r^2 per hyperparameter."""
    lines = ["| hyperparameter | value | reward (mean +/- 1 sigma over seeds) |", "|---|---|---|"]
    for name, d in summary.items():
        for p in d.values:
            lines.append(f"| {name} | {p.value:g} | {p.mean:.4f} +/- {p.std:.4f} |")
    lines += ["", "| hyperparameter | slope | r^2 |", "|---|---|---|"]
    for name, d in summary.items():
        f = d.fit
        cell = "-" if f.slope is None else f"{f.slope:.4g} | {f.r2:.3f}"
        lines.append(f"| {name} | {cell} |")
    return "\n".join(lines) + "\n"


def sensitivity(
    task: str,
    preset: str | Preset,
    out: Path,
    *,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    trainer: str = "jax",
) -> SensitivityResult:
    """Run (or resume) the study into ``out``; writes results.json, table3.md, fig10.png.

    ``trainer``: ``jax`` (default: learning parity with stable-baselines3 shown on both tasks,
    README) or ``sb3``.
    """
    if isinstance(preset, str) and preset not in PRESETS:
        raise ConfigError("preset", preset, f"choose one of {sorted(PRESETS)}")
    if trainer not in TRAINERS:
        raise ConfigError("trainer", trainer, f"choose one of {list(TRAINERS)}")
    pr = PRESETS[preset] if isinstance(preset, str) else preset
    out = Path(out)
    rows = jobs_for(task, pr, out, trainer)
    kw: dict[str, Any] = {
        "backend": backend,
        "address": address,
        "workers": workers,
        "progress": progress,
    }
    if trainer == "jax":
        found, failed = _run_batched(rows, out, **kw)
    else:
        res = run_study([j for _, _, j in rows], out, **kw)
        found, failed = res.results, sorted(res.failed)
    summary = summarise(rows, found)
    walls = [r["wall_s"] for r in found.values()]
    results = SensitivityResult(
        schema=SCHEMA, task=task,
        preset=preset if isinstance(preset, str) else "custom", preset_values=plain(asdict(pr)),
        trainer=trainer, eval_seed=EVAL_SEED, hyperparameters=summary,
        jobs=len({j.id for _, _, j in rows}), finished=len(found), failed=sorted(failed),
        job_wall_s=JobWall(float(np.mean(walls)) if walls else None, float(sum(walls))),
    )  # fmt: skip
    (out / "results.json").write_text(json.dumps(results.to_json(), indent=1))
    (out / "table3.md").write_text(markdown(summary))
    plot(summary, task, out / "fig10.png")
    return results
