"""Hyperparameter sensitivity (paper Sec. V.A, Table 3, Figs. 10-11).

One hyperparameter at a time is moved over its Table 3 range while the others stay at the
baseline (gamma 0.99, n_steps 64, clip 0.3, entropy 0.1); every value is trained over several
seeds (one study job each, :mod:`opsrl.studies.runner`) and the final policy evaluated on 100
random ICs (seeds 1000, ...). Per value: mean and 1 sigma (over seeds) of the evaluated mean
reward; per hyperparameter: a least-squares line (``scipy.stats.linregress``, slope and r^2)
through all (value, seed reward) points, as the paper's Figs. 10-11 draw.

The trainer is a job parameter (``trainer: sb3``: :func:`opsrl.agents.ppo.train`) so another
trainer can plug in with the same job records.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.errors import ConfigError
from opsrl.studies.runner import Job, run_study

SCHEMA = "opsrl-sensitivity/1"
EVAL_SEED = 1000
JOB_FN = "opsrl.studies.sensitivity:train_and_evaluate"
TRAINERS = ("sb3",)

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


def train_and_evaluate(cfg: dict[str, Any]) -> dict[str, Any]:
    """Study job: train one configuration, evaluate it on random ICs; plain-data result.

    ``cfg`` holds ``trainer`` (``sb3``), ``train`` (TrainConfig fields), ``run_dir`` and
    ``episodes``. Returns the evaluated mean / std / failure rate and the training summary.
    """
    from opsrl.agents.evaluate import evaluate
    from opsrl.agents.policy import SB3Policy
    from opsrl.agents.ppo import load_run, train
    from opsrl.config import from_dict

    if cfg.get("trainer", "sb3") not in TRAINERS:
        raise ConfigError("trainer", cfg.get("trainer"), f"choose one of {list(TRAINERS)}")
    tc = from_dict(cfg["train"], source="sensitivity job")
    run_dir = Path(cfg["run_dir"])
    summary = train(tc, run_dir, force=True, progress=False)
    _, model = load_run(run_dir)
    res = evaluate(
        SB3Policy(model), tc.task, episodes=int(cfg["episodes"]), ic="random",
        obs_model=tc.obs_model, seed=EVAL_SEED,
    )  # fmt: skip
    return {
        "mean": res.mean,
        "std": res.std,
        "failure_rate": res.failure_rate,
        "train_wall_s": summary["wall_s"],
        "timesteps": summary["num_timesteps"],
    }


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
                tc = base.replace(**{name: type(getattr(base, name))(v), "seed": seed})
                conf = {"trainer": trainer, "train": tc.to_dict(), "episodes": pr.episodes}
                probe = Job(JOB_FN, conf)
                conf["run_dir"] = str(out / "runs" / probe.id)
                rows.append((name, v, Job(JOB_FN, conf)))
    return rows


def summarise(rows: list[tuple[str, Any, Job]], results: dict[str, Any]) -> dict[str, Any]:
    """Per hyperparameter: per-value mean / 1 sigma over seeds and the linear fit."""
    from scipy.stats import linregress

    out: dict[str, Any] = {}
    for name in dict.fromkeys(r[0] for r in rows):
        pts = [(v, results[j.id]["mean"]) for n, v, j in rows if n == name and j.id in results]
        values = sorted({v for v, _ in pts})
        per = []
        for v in values:
            at = [y for x, y in pts if x == v]
            per.append({"value": v, "mean": float(np.mean(at)), "std": float(np.std(at)),
                        "n": len(at)})  # fmt: skip
        fit: dict[str, Any] = {"slope": None, "intercept": None, "r2": None}
        xs, ys = np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)
        if len(set(xs)) >= 2:
            lr = linregress(xs, ys)
            r2 = float(lr.rvalue**2) if math.isfinite(lr.rvalue) else 0.0
            fit = {"slope": float(lr.slope), "intercept": float(lr.intercept), "r2": r2}
        out[name] = {"values": per, "fit": fit}
    return out


def plot(summary: dict[str, Any], task: str, path: Path) -> None:
    """Figs. 10-11's layout: one panel per hyperparameter, dots = mean, band = 1 sigma, fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        per = summary[name]["values"]
        x = np.array([p["value"] for p in per], float)
        m = np.array([p["mean"] for p in per])
        s = np.array([p["std"] for p in per])
        ax.fill_between(x, m - s, m + s, alpha=0.3)
        ax.plot(x, m, "o")
        fit = summary[name]["fit"]
        if fit["slope"] is not None:
            ax.plot(x, fit["intercept"] + fit["slope"] * x, "--",
                    label=f"slope {fit['slope']:.3g}, r$^2$ {fit['r2']:.2f}")  # fmt: skip
            ax.legend(fontsize=7)
        ax.set_xlabel(name)
        ax.set_ylabel("evaluated reward")
    fig.suptitle(f"{task}: PPO reward vs hyperparameters (Table 3 grid)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(summary: dict[str, Any]) -> str:
    """Table: hyperparameter, value, mean +/- 1 sigma; slope and r^2 per hyperparameter."""
    lines = ["| hyperparameter | value | reward (mean +/- 1 sigma over seeds) |", "|---|---|---|"]
    for name, d in summary.items():
        for p in d["values"]:
            lines.append(f"| {name} | {p['value']:g} | {p['mean']:.4f} +/- {p['std']:.4f} |")
    lines += ["", "| hyperparameter | slope | r^2 |", "|---|---|---|"]
    for name, d in summary.items():
        f = d["fit"]
        cell = "-" if f["slope"] is None else f"{f['slope']:.4g} | {f['r2']:.3f}"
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
    trainer: str = "sb3",
) -> dict[str, Any]:
    """Run (or resume) the study into ``out``; writes results.json, table3.md, fig10.png."""
    if isinstance(preset, str) and preset not in PRESETS:
        raise ConfigError("preset", preset, f"choose one of {sorted(PRESETS)}")
    if trainer not in TRAINERS:
        raise ConfigError("trainer", trainer, f"choose one of {list(TRAINERS)}")
    pr = PRESETS[preset] if isinstance(preset, str) else preset
    out = Path(out)
    rows = jobs_for(task, pr, out, trainer)
    res = run_study([j for _, _, j in rows], out, backend=backend, address=address,
                    workers=workers, progress=progress)  # fmt: skip
    summary = summarise(rows, res.results)
    walls = [r["wall_s"] for r in res.results.values()]
    results = {
        "schema": SCHEMA, "task": task,
        "preset": preset if isinstance(preset, str) else "custom", "preset_values": asdict(pr),
        "trainer": trainer, "eval_seed": EVAL_SEED, "hyperparameters": summary,
        "jobs": len(rows), "finished": len(res.results), "failed": sorted(res.failed),
        "job_wall_s": {"mean": float(np.mean(walls)) if walls else None, "sum": float(sum(walls))},
    }  # fmt: skip
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "table3.md").write_text(markdown(summary))
    plot(summary, task, out / "fig10.png")
    return results
