"""The paper's performance comparison (Sec. V.B): Table 4 and Fig. 9.

``compare(task, preset, out)`` trains (or reuses) PPO and shielded PPO, runs the timeline GA
on the demonstration IC, and evaluates the heuristic (Algorithm 2), the GA timeline (also
behind the shield), PPO, shielded PPO and random on the demonstration IC (``episodes`` runs,
noise seeds 1000, 1001, ...) and on ``episodes`` random ICs (seeds 1000, ...). On tasks with
a process backend (LEO: Basilisk) every agent is re-evaluated there too, a few episodes per
agent, in parallel processes (one simulation per process) on the job runner
(:mod:`opsrl.jobs`), whose Ctrl-C / SIGTERM behaviour they share with the studies: queued
evaluations are cancelled, running ones terminated, finished ones kept.

Every part (a training run, the GA, one evaluation, one demonstration trace) is written to
``out/parts/<name>.json`` atomically when it finishes and skipped when present (the runner's
:class:`~opsrl.jobs.ResultCache`), so an interrupted compare resumes where it stopped;
training and the GA resume mid-way from their own checkpoints. ``results.json`` and
``table4.md`` are assembled from the parts.

Fig. 9 compares best reward so far against environment interactions: the GA's best fitness
(demonstration IC) against PPO's training reward (its ``metrics.csv``: evaluated reward when
logged, else the rollout mean episode reward, over random ICs). The ratio reported is the
interactions PPO needed to first reach the GA's best reward divided by the interactions the
GA needed to reach it (the paper: PPO needs 10-100x fewer, a ratio of 0.01-0.1); when PPO
never reaches it, the ratio is taken at the lower of the two best rewards.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.agents.evaluate import evaluate
from opsrl.agents.policy import Policy, baseline_policy
from opsrl.agents.timeline_ga import GAConfig, load_timeline, run_ga
from opsrl.envs.core import BatchCore
from opsrl.jobs import Job, ResultCache, run_jobs, write_json
from opsrl.results.compare import SCHEMA as COMPARE_SCHEMA
from opsrl.results.compare import CompareResult, slug
from opsrl.studies.specs import agent_specs
from opsrl.tasks.base import CompareBudget, ConfigError, Task, get_task

SCHEMA = COMPARE_SCHEMA
EVAL_SEED = 1000
AGENTS = ("heuristic", "GA timeline", "shielded GA timeline", "PPO", "shielded PPO", "random")

Preset = CompareBudget
"""Budget of one compare: a task declares one per preset name (``Task.presets.compare``)."""


def preset_for(task: str, preset: str) -> Preset:
    """The study sizes of ``preset`` declared by ``task`` (ConfigError naming it if none)."""
    return get_task(task).compare_budget(preset)


def paper_table4(t: Task) -> dict[str, tuple[float, float]]:
    """The paper's Table 4 rows the task declares (agent -> (demonstration, random))."""
    return dict(t.presets.paper_table4) if t.presets is not None else {}


# -- parts on disk -----------------------------------------------------------------------


def parts_cache(out: Path) -> ResultCache:
    """The compare's resume cache: ``out/parts/<name>.json``, each part's data as written.

    The same :class:`~opsrl.jobs.ResultCache` as a study's ``jobs/`` (atomic writes, a rerun
    skips what is there), in its plain layout, which the report reads.
    """
    return ResultCache(Path(out) / "parts", plain=True)


def _part(out: Path, name: str, make: Callable[[], Any], log: Callable[[str], None]) -> Any:
    """The part ``name``: read from disk if finished, else made, timed and written."""
    cache = parts_cache(out)
    found = cache.get(name)
    if found is not None:
        log(f"{name}: kept from {cache.path(name)}")
        return found
    t0 = time.perf_counter()
    data = make()
    data["wall_s"] = time.perf_counter() - t0
    cache.put(name, data)
    log(f"{name}: {data['wall_s']:.1f} s")
    return data


# -- agents as plain data (rebuilt in worker processes: opsrl.studies.specs) -------------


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


EVAL_JOB = "opsrl.studies.compare:evaluation_job"
"""The job function of a process-backend evaluation (run by :func:`opsrl.jobs.run_jobs`)."""


def evaluation_job(cfg: dict[str, Any]) -> dict[str, Any]:
    """:func:`evaluate_agent` as a job: ``cfg`` holds spec, task, ic, episodes, backend."""
    return evaluate_agent(cfg["spec"], cfg["task"], cfg["ic"], cfg["episodes"], cfg["backend"])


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
) -> CompareResult:
    """Run (or resume) the comparison into ``out``; returns its results (results.json).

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
    result = CompareResult.from_json(results)
    write_json(out / "results.json", result.to_json())
    (out / "table4.md").write_text(result.table4().to_markdown())
    return result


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
    write_json(marker, settings)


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
    if process_backends:
        evals.update(process_evaluations(out, t, specs, pr.process_episodes, workers, log))
    return evals


def process_evaluations(
    out: Path,
    t: Task,
    specs: dict[str, dict[str, Any]],
    episodes: int,
    workers: int | None,
    log: Callable[[str], None],
    fn: str = EVAL_JOB,
) -> dict[tuple[str, str], dict[str, Any]]:
    """Every agent on the task's process backends, one fresh process (simulation) per job.

    The jobs run on :func:`opsrl.jobs.run_jobs` with the compare's parts as the cache, so a
    rerun skips finished evaluations and Ctrl-C stops the pool at once (finished parts kept).
    ``fn`` is the job function (:data:`EVAL_JOB`; ``fn(config)`` with the job's config).
    """
    jobs: dict[tuple[str, str], Job] = {}
    for pb in sorted(t.process_backends):
        for name, spec in specs.items():
            for ic in ("demo", "random"):
                cfg = {"spec": spec, "task": t.name, "ic": ic, "episodes": episodes, "backend": pb}
                jobs[name, f"{pb}-{ic}"] = Job(fn, cfg, name=f"eval-{slug(name)}-{pb}-{ic}")
    cache = parts_cache(out)
    for job in jobs.values():
        if cache.get(job.key) is not None:
            log(f"{job.key}: kept from {cache.path(job.key)}")

    def done(job: Job, d: dict[str, Any]) -> None:
        log(f"{job.key}: {d['mean']:.4f} ({len(d['returns'])} episodes)")

    res = run_jobs(
        jobs.values(),
        cache,
        workers=workers or max(1, min(len(jobs), os.cpu_count() or 1)),
        fresh_workers=True,
        progress=False,
        on_result=done,
        log=log,
    )
    res.raise_if_failed("compare")
    return {ident: res.results[job.key] for ident, job in jobs.items()}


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
        "paper_table4": paper_table4(t),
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
