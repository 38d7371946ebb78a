"""The paper's performance comparison (Sec. V.B): Table 4 and Fig. 9.

``compare(task, preset, out)`` trains (or reuses) PPO and shielded PPO, runs the timeline GA
on the demonstration IC, and evaluates the heuristic (Algorithm 2), the GA timeline (also
behind the shield), PPO, shielded PPO and random on the demonstration IC (``episodes`` runs,
noise seeds 1000, 1001, ...) and on ``episodes`` random ICs (seeds 1000, ...). On tasks with
a process backend (LEO: Basilisk) every agent is re-evaluated there too, a few episodes per
agent, in parallel processes (one simulation per process).

Every part (a training run, the GA, one evaluation, one demonstration trace) is written to
``out/parts/<name>.json`` atomically when it finishes and skipped when present, so an
interrupted compare resumes where it stopped; training and the GA resume mid-way from their
own checkpoints. ``results.json`` and ``table4.md`` are assembled from the parts.

Fig. 9 compares best reward so far against environment interactions: the GA's best fitness
(demonstration IC) against PPO's training reward (its ``metrics.csv``: evaluated reward when
logged, else the rollout mean episode reward, over random ICs). The ratio reported is the
interactions PPO needed to first reach the GA's best reward divided by the interactions the
GA needed to reach it (the paper: PPO needs 10-100x fewer, a ratio of 0.01-0.1); when PPO
never reaches it, the ratio is taken at the lower of the two best rewards.
"""

from __future__ import annotations

import concurrent.futures
import functools
import json
import math
import multiprocessing
import os
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.agents.evaluate import evaluate
from opsrl.agents.policy import Policy, baseline_policy
from opsrl.agents.timeline_ga import GAConfig, load_timeline, run_ga
from opsrl.envs.core import BatchCore
from opsrl.studies.runner import _write_json
from opsrl.tasks.base import ConfigError, Task, get_task

SCHEMA = "opsrl-compare/1"
EVAL_SEED = 1000
AGENTS = ("heuristic", "GA timeline", "shielded GA timeline", "PPO", "shielded PPO", "random")

# Paper Table 4 (mean over 100 runs), demonstration and random ICs.
PAPER_TABLE4: dict[str, dict[str, tuple[float, float]]] = {
    "stationkeep": {
        "heuristic": (0.0001779, 0.002402),
        "GA timeline": (0.1513, 0.1445),
        "PPO": (0.2983, 0.3001),
        "shielded PPO": (0.2955, 0.2919),
    },
    "leo": {
        "heuristic": (0.8500, 0.7372),
        "GA timeline": (0.8700, -0.5576),
        "PPO": (0.8024, 0.7624),
        "shielded PPO": (0.8406, 0.8038),
    },
}


@dataclass(frozen=True)
class Preset:
    """Budget of one compare (decisions of PPO, generations of the GA, evaluation sizes)."""

    ppo_timesteps: int
    """Decisions per PPO run (plain and shielded)."""
    ga_generations: int
    """GA generations after generation 0 (population 24, Table 2)."""
    ga_noise_seeds: int = 8
    """Noise seeds per GA fitness on noisy tasks (see :mod:`opsrl.agents.timeline_ga`)."""
    episodes: int = 100
    """Evaluation episodes per agent and IC set (Table 4: 100)."""
    process_episodes: int = 10
    """Episodes per agent and IC set on the process backend (Basilisk)."""


# quick: PPO 300k decisions per run, GA 150 generations on LEO (24 x 540 x 151 = 1.96M
# decisions) and 60 on stationkeeping (24 x 8 x 100 x 61 = 1.17M), 100 surrogate episodes per
# agent and IC set, 2 Basilisk episodes per agent and IC set (24 in all, ~7 s each).
# Measured on this 2-core machine at load average 6-8 (other jobs running): LEO 7.9 min
# (PPO 42 s each, GA 17 s, surrogate evaluations 13 s, Basilisk 618 s of process time),
# stationkeeping 3.3 min. Idle, from the component speeds (PPO 17k steps/s, Basilisk 7 s per
# episode on 2 processes): LEO ~2.5 min. PPO still learns: 0.88 on random ICs (LEO).
# paper: 1M PPO decisions (the paper's Table 3 runs); the GA gets ~10x PPO's interactions
# (800 generations x 24 x 540 = 10.4M on LEO, 300 x 24 x 8 x 100 = 5.8M on stationkeeping),
# since the paper's Fig. 9 has the GA needing 10-100x more; 10 Basilisk episodes per agent
# and IC set (120 episodes, ~7 min on 2 processes).
PRESETS: dict[str, dict[str, Preset]] = {
    "quick": {
        "leo": Preset(300_000, 150, process_episodes=2),
        "stationkeep": Preset(300_000, 60, process_episodes=2),
    },
    "paper": {
        "leo": Preset(1_000_000, 800, process_episodes=10),
        "stationkeep": Preset(1_000_000, 300, process_episodes=10),
    },
}


def preset_for(task: str, preset: str) -> Preset:
    """The study sizes of ``preset`` for ``task`` (stationkeep's if the task has none)."""
    if preset not in PRESETS:
        raise ConfigError("preset", preset, f"choose one of {sorted(PRESETS)}")
    table = PRESETS[preset]
    return table.get(task, table["stationkeep"])


# -- parts on disk -----------------------------------------------------------------------


def slug(name: str) -> str:
    """``name`` lower-cased with runs of other characters as ``-`` (file names of parts)."""
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def _part(out: Path, name: str, make: Callable[[], Any], log: Callable[[str], None]) -> Any:
    """The part ``name``: read from disk if finished, else made, timed and written."""
    path = out / "parts" / f"{name}.json"
    if path.exists():
        log(f"{name}: kept from {path}")
        return json.loads(path.read_text())
    t0 = time.perf_counter()
    data = make()
    data["wall_s"] = time.perf_counter() - t0
    _write_json(path, data)
    log(f"{name}: {data['wall_s']:.1f} s")
    return data


# -- agents as plain data (rebuilt in worker processes) ----------------------------------


def agent_specs(out: Path, task: str) -> dict[str, dict[str, Any]]:
    """Agent name -> plain-data description (what a worker process needs to rebuild it)."""
    return {
        "heuristic": {"kind": "baseline", "arg": "heuristic", "shield": False},
        "GA timeline": {
            "kind": "timeline",
            "arg": str(out / "ga" / "timeline.json"),
            "shield": False,
        },
        "shielded GA timeline": {
            "kind": "timeline",
            "arg": str(out / "ga" / "timeline.json"),
            "shield": True,
        },
        "PPO": {"kind": "ppo", "arg": str(out / "ppo"), "shield": False},
        "shielded PPO": {"kind": "ppo", "arg": str(out / "shielded_ppo"), "shield": True},
        "random": {"kind": "baseline", "arg": "random", "shield": False},
    }


def make_policy(spec: dict[str, Any], task: str) -> tuple[Policy, str, Any]:
    """(policy, obs_model, shield or None) of an agent spec."""
    from opsrl.envs.shielding import default_shield

    t = get_task(task)
    lam = 1.0
    obs_model = "ldr"
    if spec["kind"] == "ppo":
        from opsrl.agents.trainers import load_run

        run = load_run(Path(spec["arg"]))
        policy: Policy = run.policy
        policy.name = "PPO"
        obs_model, lam = run.cfg.obs_model, run.cfg.shield_lambda
    elif spec["kind"] == "timeline":
        policy = load_timeline(Path(spec["arg"]))
    else:
        policy = baseline_policy(spec["arg"], t.n_modes, 0, task=t.name, obs_model=obs_model)
    shield = default_shield(t.name, lam) if spec["shield"] else None
    return policy, obs_model, shield


class CountingShield:
    """Delegates to a shield and records which rows it overrode at every call."""

    def __init__(self, shield: Any) -> None:
        self.shield = shield
        self.calls: list[np.ndarray] = []

    def filter(self, summary: Any, actions: Any) -> tuple[Any, Any]:
        """The wrapped shield's filter, recording which rows it overrode."""
        modes, intervened = self.shield.filter(summary, actions)
        self.calls.append(np.asarray(intervened, dtype=bool).copy())
        return modes, intervened

    def __getattr__(self, name: str) -> Any:
        return getattr(self.shield, name)

    def per_episode(self, lengths: list[int]) -> list[int]:
        """Interventions of each episode of one ``evaluate`` call.

        Batched evaluation steps all episodes from call 0 (row i lives ``lengths[i]`` calls);
        one-at-a-time evaluation (process backends) runs them back to back.
        """
        if not self.calls:
            return [0] * len(lengths)
        width = len(self.calls[0])
        if width == len(lengths):
            m = np.stack(self.calls)
            return [int(m[:n, i].sum()) for i, n in enumerate(lengths)]
        flat = np.concatenate(self.calls)
        ends = np.cumsum(lengths)
        return [int(flat[e - n : e].sum()) for n, e in zip(lengths, ends, strict=True)]


def evaluate_agent(
    spec: dict[str, Any], task: str, ic: str, episodes: int, backend: str | None = None
) -> dict[str, Any]:
    """Evaluate one agent (seeds EVAL_SEED + i) with shield-intervention counts."""
    policy, obs_model, shield = make_policy(spec, task)
    counting = CountingShield(shield) if shield is not None else None
    res = evaluate(
        policy,
        task,
        episodes=episodes,
        ic=ic,
        obs_model=obs_model,
        seed=EVAL_SEED,
        backend=backend,
        task_params=spec.get("task_params") or {},
        shield=counting,
    )
    d = res.to_dict()
    d["backend"] = backend or get_task(task).default_backend
    if counting is not None:
        iv = counting.per_episode(res.lengths)
        d["interventions"] = iv
        d["intervention_rate"] = sum(iv) / max(1, sum(res.lengths))
    else:
        d["interventions"] = None
        d["intervention_rate"] = None
    return d


def _worker_eval(args: tuple[dict[str, Any], str, str, int, str]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    d = evaluate_agent(*args)
    d["wall_s"] = time.perf_counter() - t0
    return d


def trace_episode(
    spec: dict[str, Any], task: str, name: str | None = None, seed: int = EVAL_SEED
) -> dict[str, Any]:
    """One demonstration-IC episode of an agent, step by step, for the report's timeline."""
    from opsrl.envs.shielding import default_shield

    policy, obs_model, shield = make_policy(spec, task)
    t = get_task(task)
    core = BatchCore(
        t,
        1,
        obs_model=obs_model,
        ic="demo",
        autoreset=False,
        shield=shield,
        **(spec.get("task_params") or {}),
    )
    core.seed([seed])
    obs = core.reset()
    summ = {k: [float(np.asarray(v)[0])] for k, v in core.summary().items()}
    modes, proposed, intervened, rewards = [], [], [], []
    failure = ""
    for _ in range(core.max_steps):
        a = policy.act(obs, core.t.copy())
        out = core.step(a)
        proposed.append(int(np.asarray(a).reshape(-1)[0]))
        modes.append(int(out.info["mode"][0]))
        intervened.append(bool(out.info["shield_intervened"][0]))
        rewards.append(float(out.reward[0]))
        for k in summ:
            summ[k].append(float(np.asarray(out.info[k])[0]))
        obs = out.obs
        if out.terminated[0] or out.truncated[0]:
            failure = str(core.failure_names(out.failure)[0])
            break
    ab = (shield or default_shield(t.name)).abstraction
    limits = [
        {
            "key": v.key,
            "thresholds": list(v.thresholds),
            "labels": list(v.labels),
            "failure": sorted(v.failure),
        }
        for v in ab.variables
    ]
    return {
        "agent": name or policy.name,
        "mode_names": list(t.mode_names),
        "modes": modes,
        "proposed": proposed,
        "shield_intervened": intervened,
        "reward": rewards,
        "return": float(sum(rewards)),
        "failure": failure,
        "summary": summ,
        "limits": limits,
        "decision_dt_s": float(getattr(core.params, "decision_dt_s", math.nan)),
    }


# -- PPO runs ----------------------------------------------------------------------------


def _train_part(
    out: Path, name: str, cfg: Any, progress: bool, log: Callable[[str], None]
) -> dict[str, Any]:
    from opsrl.agents import trainers

    run_dir = out / name

    def make() -> dict[str, Any]:
        res: dict[str, Any] | None = None
        if run_dir.exists() and any(run_dir.iterdir()):
            try:
                res = trainers.resume(run_dir, cfg.timesteps, progress=progress, cfg=cfg)
                log(f"{name}: resumed")
            except ConfigError:
                res = None  # nothing resumable: start again
        if res is None:
            res = trainers.train(cfg, run_dir, force=True, progress=progress)
        return {"run_dir": name, "timesteps": cfg.timesteps, "train": res}

    return dict(_part(out, f"train-{slug(name)}", make, log))


def read_metrics(run_dir: Path) -> dict[str, Any] | None:
    """PPO's learning curve from its ``metrics.csv``: interactions, reward, failure rate."""
    paths = sorted(Path(run_dir).rglob("metrics.csv"))
    if not paths:
        return None
    import pandas as pd

    df = pd.read_csv(paths[0])
    # stable-baselines3's logger names the columns time/..., rollout/...; the jax trainer's
    # metrics.csv num_timesteps and ep_return_mean (the mean training episode return)
    x = next((c for c in ("time/total_timesteps", "num_timesteps") if c in df.columns), None)
    if x is None:
        return None
    rew = next(
        (c for c in df.columns if c.startswith("eval/") and "reward" in c),
        next((c for c in ("rollout/ep_rew_mean", "ep_return_mean") if c in df.columns), None),
    )
    if rew is None:
        return None
    sub = df[[x, rew]].dropna()
    fail = next((c for c in df.columns if "fail" in c), None)
    curve: dict[str, Any] = {
        "column": rew,
        "interactions": sub[x].astype(int).tolist(),
        "reward": sub[rew].astype(float).tolist(),
    }
    if fail is not None:
        f = df[[x, fail]].dropna()
        curve["failure_column"] = fail
        curve["failure_interactions"] = f[x].astype(int).tolist()
        curve["failure_rate"] = f[fail].astype(float).tolist()
    return curve


def first_reach(xs: list[float], ys: list[float], level: float) -> float | None:
    """Smallest x at which the running maximum of y reaches ``level``."""
    best = -math.inf
    for x, y in zip(xs, ys, strict=True):
        best = max(best, y)
        if best >= level - 1e-12:
            return float(x)
    return None


def fig9_ratio(ga: dict[str, Any], ppo: dict[str, Any] | None) -> dict[str, Any]:
    """Interactions PPO needs to reach the GA's best reward / the GA's (see module doc)."""
    gx = [h["interactions"] for h in ga["history"]]
    gy = [h["best_so_far"] for h in ga["history"]]
    ga_best = max(gy)
    out: dict[str, Any] = {
        "ga_best": ga_best,
        "ga_interactions_to_best": first_reach(gx, gy, ga_best),
    }
    if ppo is None or not ppo["reward"]:
        return {**out, "ratio": None, "note": "no PPO curve"}
    ppo_best = max(ppo["reward"])
    out["ppo_best"] = ppo_best
    reach = first_reach(ppo["interactions"], ppo["reward"], ga_best)
    if reach is not None:
        out.update(
            ppo_interactions=reach,
            ratio=reach / out["ga_interactions_to_best"],
            level=ga_best,
            reached=True,
        )
    else:
        level = min(ga_best, ppo_best)
        p = first_reach(ppo["interactions"], ppo["reward"], level)
        g = first_reach(gx, gy, level)
        out.update(
            ppo_interactions=p, ratio=(p / g) if p and g else None, level=level, reached=False
        )
    return out


# -- the study ---------------------------------------------------------------------------


def compare(
    task: str,
    preset: str,
    out: Path,
    *,
    seed: int = 0,
    progress: bool = True,
    workers: int | None = None,
    log: Callable[[str], None] = print,
    preset_override: Preset | None = None,
    process_backends: bool = True,
    task_params: dict[str, Any] | None = None,
    trainer: str = "sb3",
) -> dict[str, Any]:
    """Run (or resume) the comparison into ``out``; returns the results dict (results.json).

    ``task_params`` overrides the task's nominal parameters for every agent (training, GA,
    evaluation on every backend), e.g. Table 5's ``{"load_w": 7.0}``. ``trainer`` trains PPO
    and shielded PPO (:mod:`opsrl.agents.trainers`; ``sb3`` or ``jax``); a directory keeps the
    trainer it was started with (``compare.json``).
    """
    from opsrl.config import TrainConfig

    t = get_task(task)
    pr = preset_override or preset_for(t.name, preset)
    out = Path(out)
    tp = dict(task_params or {})
    t.params_type.nominal().replace(**tp)  # ConfigError names a bad override before any work
    settings = {
        "schema": SCHEMA,
        "task": t.name,
        "preset": preset,
        "values": asdict(pr),
        "seed": seed,
        **({"task_params": tp} if tp else {}),
        **({"trainer": trainer} if trainer != "sb3" else {}),  # sb3: as written before
    }
    _claim_out(out, settings)
    t_start = time.perf_counter()
    specs = agent_specs(out, t.name)
    for spec in specs.values():
        spec["task_params"] = tp
    trained: dict[str, dict[str, Any]] = {}
    for name, shield in (("ppo", False), ("shielded_ppo", True)):
        cfg = TrainConfig(
            task=t.name,
            timesteps=pr.ppo_timesteps,
            seed=seed,
            shield=shield,
            task_params=tp,
            trainer=trainer,
        )
        trained[name] = _train_part(out, name, cfg, progress, log)
    ga = _ga_part(out, t.name, pr, seed, log, tp)
    evals = _evaluations(out, t, specs, pr, process_backends, workers, log)
    trace_wall = 0.0
    for name, spec in specs.items():  # demonstration traces, on disk for the report
        tr = _part(
            out, f"trace-{slug(name)}", functools.partial(trace_episode, spec, t.name, name), log
        )
        trace_wall += tr["wall_s"]
    results = _results(out, t, preset, pr, seed, specs, trained, ga, evals, process_backends)
    results["wall_s"]["traces"] = trace_wall
    results["wall_s"]["this_call"] = time.perf_counter() - t_start
    _write_json(out / "results.json", results)
    (out / "table4.md").write_text(markdown_table(results))
    return results


def _claim_out(out: Path, settings: dict[str, Any]) -> None:
    """Make ``out`` this study's directory: new, empty, or a resumable one with equal settings."""
    marker = out / "compare.json"
    if marker.exists():
        saved = json.loads(marker.read_text())
        if saved != settings:
            raise ConfigError(
                "out", str(out), f"holds a compare with other settings ({saved}); use another --out"
            )
    elif out.exists() and any(out.iterdir()):
        raise ConfigError("out", str(out), "exists and is not a compare directory")
    out.mkdir(parents=True, exist_ok=True)
    _write_json(marker, settings)


def _ga_part(
    out: Path,
    task: str,
    pr: Preset,
    seed: int,
    log: Callable[[str], None],
    task_params: dict[str, Any],
) -> dict[str, Any]:
    """The timeline GA search (paper Table 2), resumed from its state file if there is one."""
    ga_cfg = GAConfig(
        task=task,
        generations=pr.ga_generations,
        noise_seeds=pr.ga_noise_seeds,
        seed=seed,
        task_params=dict(task_params),
    )

    def run_ga_part() -> dict[str, Any]:
        ga_dir = out / "ga"
        resume = (ga_dir / "ga_state.json").exists()
        pol = run_ga(ga_cfg, ga_dir, resume=resume, force=not resume)
        return {
            "fitness": pol.fitness,
            "interactions": pol.interactions,
            "history": pol.history,
            "config": ga_cfg.to_dict(),
        }

    return _part(out, "ga", run_ga_part, log)


def _evaluations(
    out: Path,
    t: Task,
    specs: dict[str, dict[str, Any]],
    pr: Preset,
    process_backends: bool,
    workers: int | None,
    log: Callable[[str], None],
) -> dict[tuple[str, str], dict[str, Any]]:
    """Every agent on demo and random ICs: default backend in-process, others in processes.

    Returns:
        ``(agent name, "<backend>-<ic>")`` -> the evaluation part (returns, rates, wall_s).
    """
    evals: dict[tuple[str, str], dict[str, Any]] = {}
    for name, spec in specs.items():
        for ic in ("demo", "random"):
            key = f"eval-{slug(name)}-{t.default_backend}-{ic}"
            evals[name, f"{t.default_backend}-{ic}"] = _part(
                out,
                key,
                functools.partial(evaluate_agent, spec, t.name, ic, pr.episodes),
                log,
            )
    for pb in sorted(t.process_backends) if process_backends else []:
        jobs = []
        for name, spec in specs.items():
            for ic in ("demo", "random"):
                key = f"eval-{slug(name)}-{pb}-{ic}"
                if (out / "parts" / f"{key}.json").exists():
                    evals[name, f"{pb}-{ic}"] = _part(out, key, dict, log)
                else:
                    jobs.append(
                        ((name, f"{pb}-{ic}"), key, (spec, t.name, ic, pr.process_episodes, pb))
                    )
        evals.update(_run_parallel(out, jobs, workers, log))
    return evals


def _results(
    out: Path,
    t: Task,
    preset: str,
    pr: Preset,
    seed: int,
    specs: dict[str, dict[str, Any]],
    trained: dict[str, dict[str, Any]],
    ga: dict[str, Any],
    evals: dict[tuple[str, str], dict[str, Any]],
    process_backends: bool,
) -> dict[str, Any]:
    """The results document (results.json) without the trace and this-call wall times."""
    curves = {n: read_metrics(out / n) for n in ("ppo", "shielded_ppo")}
    fig9 = {
        "ga": {
            "interactions": [h["interactions"] for h in ga["history"]],
            "best_so_far": [h["best_so_far"] for h in ga["history"]],
        },
        "PPO": curves["ppo"],
        "shielded PPO": curves["shielded_ppo"],
        "ratio": fig9_ratio(ga, curves["ppo"]),
        "ratio_shielded": fig9_ratio(ga, curves["shielded_ppo"]),
    }
    agents: dict[str, dict[str, Any]] = {}
    interactions = {
        "heuristic": 0,
        "random": 0,
        "GA timeline": ga["interactions"],
        "shielded GA timeline": ga["interactions"],
        "PPO": trained["ppo"]["timesteps"],
        "shielded PPO": trained["shielded_ppo"]["timesteps"],
    }
    for name in specs:
        row: dict[str, Any] = {"interactions": interactions[name], "evaluations": {}}
        for (agent, where), ev in evals.items():
            if agent == name:
                row["evaluations"][where] = _summarise(ev)
        agents[name] = row
    return {
        "schema": SCHEMA,
        "task": t.name,
        "preset": preset,
        "preset_values": asdict(pr),
        "seed": seed,
        "eval_seed": EVAL_SEED,
        "backends": [t.default_backend, *(sorted(t.process_backends) if process_backends else [])],
        "agents": agents,
        "fig9": fig9,
        "paper_table4": PAPER_TABLE4.get(t.name, {}),
        "wall_s": {
            "train-ppo": trained["ppo"]["wall_s"],
            "train-shielded_ppo": trained["shielded_ppo"]["wall_s"],
            "ga": ga["wall_s"],
            **{
                f"evaluations-{b} (sum over processes)"
                if b in t.process_backends
                else f"evaluations-{b}": sum(
                    e["wall_s"] for (_, w), e in evals.items() if w.startswith(f"{b}-")
                )
                for b in [t.default_backend, *sorted(t.process_backends)]
            },
        },
    }


def _summarise(ev: dict[str, Any]) -> dict[str, Any]:
    keep = ("mean", "std", "failure_rate", "intervention_rate", "backend", "ic", "wall_s")
    return {**{k: ev.get(k) for k in keep}, "episodes": len(ev["returns"])}


def _run_parallel(
    out: Path,
    jobs: list[tuple[tuple[str, str], str, tuple[Any, ...]]],
    workers: int | None,
    log: Callable[[str], None],
) -> dict[tuple[str, str], dict[str, Any]]:
    """Process-backend evaluations, one fresh process (one simulation) per job."""
    if not jobs:
        return {}
    n = workers or max(1, min(len(jobs), os.cpu_count() or 1))
    ctx = multiprocessing.get_context("forkserver")
    done: dict[tuple[str, str], dict[str, Any]] = {}
    with concurrent.futures.ProcessPoolExecutor(n, mp_context=ctx, max_tasks_per_child=1) as ex:
        futs = {ex.submit(_worker_eval, args): (ident, key) for ident, key, args in jobs}
        for fut in concurrent.futures.as_completed(futs):
            ident, key = futs[fut]
            d = fut.result()
            _write_json(out / "parts" / f"{key}.json", d)
            log(f"{key}: {d['mean']:.4f} ({len(d['returns'])} episodes)")
            done[ident] = d
    return done


# -- table -------------------------------------------------------------------------------


def _cell(ev: dict[str, Any] | None) -> str:
    if not ev:
        return "n/a"
    return f"{ev['mean']:.4f} +/- {ev['std']:.4f}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def markdown_table(results: dict[str, Any]) -> str:
    """Table 4's layout: mean +/- 1 sigma per IC set, failures, shield, interactions."""
    backends = results["backends"]
    head = ["algorithm"]
    for b in backends:
        head += [f"{b} demonstration", f"{b} random"]
    head += [
        "failures (demo / random)",
        "shield interventions (demo / random)",
        "env interactions",
        "paper (demo / random)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    paper = results.get("paper_table4", {})
    for name, row in results["agents"].items():
        evs = row["evaluations"]
        cells = [name]
        for b in backends:
            cells += [_cell(evs.get(f"{b}-demo")), _cell(evs.get(f"{b}-random"))]
        main = backends[0]
        d, r = evs.get(f"{main}-demo", {}), evs.get(f"{main}-random", {})
        cells.append(f"{_pct(d.get('failure_rate'))} / {_pct(r.get('failure_rate'))}")
        cells.append(f"{_pct(d.get('intervention_rate'))} / {_pct(r.get('intervention_rate'))}")
        cells.append(f"{row['interactions']:,}")
        p = paper.get(name)
        cells.append(f"{p[0]:.4g} / {p[1]:.4g}" if p else "-")
        lines.append("| " + " | ".join(cells) + " |")
    ratio = results["fig9"]["ratio"]
    if ratio.get("ratio") is not None:
        how = (
            "reaching the GA's best"
            if ratio.get("reached")
            else (f"at the common level {ratio['level']:.4f} (PPO never reached the GA's best)")
        )
        lines.append("")
        lines.append(
            f"Fig. 9: PPO needed {ratio['ratio']:.3g}x the GA's environment interactions "
            f"{how} (paper: 0.01-0.1x)."
        )
    return "\n".join(lines) + "\n"
