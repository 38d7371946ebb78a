"""The paper's performance comparison (Sec. V.B): Table 4 and Fig. 9.

``compare(task, preset, out)`` trains (or reuses) PPO and shielded PPO over the training
seeds (the preset's ``seeds``, or ``seeds=``; with the jax trainer all seeds of one agent are
one program), runs the timeline GA on the demonstration IC over the first ``ga_seeds`` of
them, and evaluates every member (agent x seed) of the heuristic (Algorithm 2), the GA
timeline (also behind the shield), PPO, shielded PPO and random on the demonstration IC
(``episodes`` runs, noise seeds 1000, 1001, ...) and on ``episodes`` random ICs (seeds 1000,
...): the same episodes for every member, so the statistics of :mod:`opsrl.studies.stats`
(:func:`compare_statistics`: mean and IQM with paired-bootstrap intervals, failure rates,
probabilities of improvement, performance profiles, the verdicts on paper Sec. V.B's claims)
keep the pairing. On tasks with a process backend (LEO: Basilisk) every member is
re-evaluated there too, ``process_episodes`` per member and IC set (random ICs only where the
budget's ``process_demo`` is False), in parallel processes (one simulation per process) on
the job runner (:mod:`opsrl.jobs`), whose Ctrl-C / SIGTERM behaviour they share with the
studies: queued evaluations are cancelled, running ones terminated, finished ones kept.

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
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.agents.evaluate import evaluate
from opsrl.agents.policy import Policy, baseline_policy
from opsrl.agents.timeline_ga import GAConfig, load_timeline, run_ga
from opsrl.envs.core import BatchCore
from opsrl.jobs import Job, JobsResult, ResultCache, run_jobs, write_json
from opsrl.results.compare import SCHEMA as COMPARE_SCHEMA
from opsrl.results.compare import CompareResult, slug
from opsrl.studies.specs import agent_spec, agent_specs  # noqa: F401 (cmp.agent_specs)
from opsrl.tasks.base import (
    EVAL_SEED,
    CompareBudget,
    ConfigError,
    Task,
    get_task,
    loads_in_a_fresh_process,
)

SCHEMA = COMPARE_SCHEMA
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
    data = _timed(make)
    cache.put(name, data)
    log(f"{name}: {data['wall_s']:.1f} s")
    return data


def _timed(make: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``make()``'s part data with its ``wall_s``."""
    t0 = time.perf_counter()
    data = make()
    data["wall_s"] = time.perf_counter() - t0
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
    """Evaluate one agent with shield-intervention counts.

    Episode ``i`` uses seed ``spec["eval_seed"] + i`` (default :data:`EVAL_SEED`): the noise
    seed on the demonstration IC, the IC's seed on random ICs.
    """
    policy, obs_model, shield = make_policy(spec, task)
    counting = CountingShield(shield) if shield is not None else None
    res = evaluate(
        policy,
        task,
        episodes=episodes,
        ic=ic,
        obs_model=obs_model,
        seed=int(spec.get("eval_seed", EVAL_SEED)),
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
    spec: dict[str, Any], task: str, name: str | None = None, seed: int | None = None
) -> dict[str, Any]:
    """One demonstration-IC episode of an agent, step by step, for the report's timeline.

    ``seed`` is the noise seed (default: the spec's ``eval_seed``, else :data:`EVAL_SEED`).
    """
    seed = int(spec.get("eval_seed", EVAL_SEED)) if seed is None else seed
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


TRAIN_JOB = "opsrl.studies.compare:training_job"
GA_JOB = "opsrl.studies.compare:ga_job"


def _learning_parts(
    out: Path,
    t: Task,
    pr: Preset,
    seeds: list[int],
    ga_seeds: list[int],
    tp: dict[str, Any],
    trainer: str,
    progress: bool,
    workers: int | None,
    log: Callable[[str], None],
) -> tuple[dict[str, dict[str, Any]], dict[int, dict[str, Any]]]:
    """PPO's and shielded PPO's training and the GA's seeds: the parts that learn.

    They are independent, so where a fresh process finds the task
    (:func:`~opsrl.tasks.base.loads_in_a_fresh_process`) and more than one CPU is given, they
    run as jobs of :func:`opsrl.jobs.run_jobs` in ``workers`` processes (default: the CPU
    count): the jax trainer computes on one core (``OPSRL_XLA_CPU_THREADS=1``), so the GA's
    seeds fill the others. Each part is the same computation either way (its own seed, its
    own directory), so the results do not depend on where it ran. Else one after another here.
    """
    several = len(ga_seeds) > 1
    cfgs = {name: _train_cfg(t.name, pr, seeds[0], shield, tp, trainer)
            for name, shield in (("ppo", False), ("shielded_ppo", True))}  # fmt: skip
    n = workers or os.cpu_count() or 1
    if n < 2 or not loads_in_a_fresh_process(t.name):
        trained = {name: _train_part(out, name, cfg, progress, log, seeds)
                   for name, cfg in cfgs.items()}  # fmt: skip
        return trained, {s: _ga_part(out, t.name, pr, s, log, tp, several) for s in ga_seeds}
    jobs = [Job(TRAIN_JOB, {"config": cfg.to_dict(), "seeds": seeds, "run_dir": name},
                context={"out": str(out)}, name=f"train-{slug(name)}")
            for name, cfg in cfgs.items()]  # fmt: skip
    jobs += [Job(GA_JOB, {"config": _ga_cfg(t.name, pr, s, tp).to_dict(), "several": several},
                 context={"out": str(out)}, name=ga_part_name(s, several))
             for s in ga_seeds]  # fmt: skip
    res = _run_parts(out, jobs, log, lambda d: f"{d['wall_s']:.1f} s",
                     workers=min(n, len(jobs)), progress=progress)  # fmt: skip
    trained = {name: dict(res.results[f"train-{slug(name)}"]) for name in cfgs}
    return trained, {s: res.results[ga_part_name(s, several)] for s in ga_seeds}


def _run_parts(
    out: Path,
    jobs: list[Job],
    log: Callable[[str], None],
    describe: Callable[[dict[str, Any]], str],
    **run: Any,
) -> JobsResult:
    """Run ``jobs`` as parts of the compare in ``out`` (finished ones kept, each logged).

    ``run`` goes to :func:`opsrl.jobs.run_jobs` (workers, fresh_workers, progress); a failed
    job is one :class:`ConfigError` naming it.
    """
    cache = parts_cache(out)
    for job in jobs:
        if cache.get(job.key) is not None:
            log(f"{job.key}: kept from {cache.path(job.key)}")

    def done(job: Job, d: dict[str, Any]) -> None:
        log(f"{job.key}: {describe(d)}")

    res = run_jobs(jobs, cache, on_result=done, log=log, **run)
    res.raise_if_failed("compare")
    return res


def training_job(cfg: dict[str, Any]) -> dict[str, Any]:
    """One agent's training part as a job (:func:`_train_part` in a worker process)."""
    from opsrl.config import from_dict

    return _timed(functools.partial(_train_run, Path(cfg["out"]), cfg["run_dir"],
                                    from_dict(cfg["config"]), False, lambda _m: None,
                                    cfg["seeds"]))  # fmt: skip


def ga_job(cfg: dict[str, Any]) -> dict[str, Any]:
    """One GA seed's part as a job (:func:`_ga_part` in a worker process)."""
    ga_cfg = GAConfig(**cfg["config"])
    return _timed(functools.partial(_ga_run, Path(cfg["out"]), ga_cfg, cfg["several"]))


def _train_part(
    out: Path,
    name: str,
    cfg: Any,
    progress: bool,
    log: Callable[[str], None],
    seeds: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Train (or resume) ``cfg`` over ``seeds`` (default: its seed) into ``out/name``.

    Several seeds are members ``out/name/seed_<s>/`` of one run (one jax program).
    """
    make = functools.partial(_train_run, out, name, cfg, progress, log, seeds)
    return dict(_part(out, f"train-{slug(name)}", make, log))


def _train_run(
    out: Path,
    name: str,
    cfg: Any,
    progress: bool,
    log: Callable[[str], None],
    seeds: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Train (or resume) ``cfg`` into ``out/name``: the training part's data (untimed)."""
    from opsrl.agents import trainers

    seeds = [cfg.seed] if seeds is None else list(seeds)
    run_dir = out / name
    res: dict[str, Any] | None = None
    if run_dir.exists() and any(run_dir.iterdir()):
        try:
            res = trainers.resume(run_dir, cfg.timesteps, progress=progress, cfg=cfg)
            log(f"{name}: resumed")
        except ConfigError:
            res = None  # nothing resumable: start again
    if res is None:
        several = list(seeds) if len(seeds) > 1 else None
        res = trainers.train(cfg, run_dir, seeds=several, force=True, progress=progress)
    return {"run_dir": name, "timesteps": cfg.timesteps, "seeds": list(seeds), "train": res}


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
    seeds: Sequence[int] | None = None,
    progress: bool = True,
    workers: int | None = None,
    log: Callable[[str], None] = print,
    preset_override: Preset | None = None,
    process_backends: bool = True,
    task_params: dict[str, Any] | None = None,
    trainer: str = "jax",
    eval_seed: int = EVAL_SEED,
) -> CompareResult:
    """Run (or resume) the comparison into ``out``; returns its results (results.json).

    ``seeds`` are PPO's and shielded PPO's training seeds (default: ``seed, seed + 1, ...``,
    the preset's ``seeds`` of them), trained as one program by the jax trainer (one after
    another by ``sb3``); the GA runs over the first ``ga_seeds`` of them. Every member (agent
    x seed) meets the same ICs, so the statistics (:mod:`opsrl.studies.stats`, bootstrap
    seeded from ``seeds[0]``) keep the pairing. ``task_params`` overrides the task's nominal
    parameters for every agent (training, GA, evaluation on every backend), e.g. Table 5's
    ``{"load_w": 7.0}``. ``trainer`` names the trainer (:mod:`opsrl.agents.trainers`); a
    directory keeps the trainer and seeds it was started with (``compare.json``).
    ``eval_seed`` is the first evaluation seed (episode ``i``: ``eval_seed + i``); a value other
    than :data:`EVAL_SEED` gives a hold-out set of ICs that no other part of a default compare
    meets.
    """
    t = get_task(task)
    pr = preset_override or preset_for(t.name, preset)
    out = Path(out)
    tp = dict(task_params or {})
    t.params_type.nominal().replace(**tp)  # ConfigError names a bad override before any work
    seed_list = _seed_list(seed, seeds, pr)
    ga_list = seed_list[: max(1, min(pr.ga_seeds, len(seed_list)))]
    settings = {
        "schema": SCHEMA,
        "task": t.name,
        "preset": preset,
        "values": asdict(pr),
        "seed": seed_list[0],
        "seeds": seed_list,
        **({"task_params": tp} if tp else {}),
        **({"eval_seed": eval_seed} if eval_seed != EVAL_SEED else {}),
        "trainer": trainer,
    }
    _claim_out(out, settings, log)
    t_start = time.perf_counter()
    members = member_specs(out, seed_list, ga_list)
    for ms in members.values():
        for _, spec in ms:
            spec["task_params"] = tp
            spec["eval_seed"] = eval_seed
    trained, ga = _learning_parts(out, t, pr, seed_list, ga_list, tp, trainer, progress,
                                  workers, log)  # fmt: skip
    evals = _evaluations(out, t, members, pr, process_backends, workers, log)
    trace_wall = 0.0
    for name, ms in members.items():  # demonstration traces (first seed), for the report
        tr = _part(
            out, f"trace-{slug(name)}", functools.partial(trace_episode, ms[0][1], t.name, name),
            log,
        )  # fmt: skip
        trace_wall += tr["wall_s"]
    results = _results(out, t, preset, pr, seed_list, ga_list, members, trained, ga, evals)
    results["wall_s"]["traces"] = trace_wall
    results["wall_s"]["this_call"] = time.perf_counter() - t_start
    result = CompareResult.from_json(results)
    write_json(out / "results.json", result.to_json())
    (out / "table4.md").write_text(result.table4().to_markdown())
    return result


def _seed_list(seed: int, seeds: Sequence[int] | None, pr: Preset) -> list[int]:
    """The training seeds: ``seeds`` as given, else ``pr.seeds`` seeds from ``seed``."""
    out = list(seeds) if seeds is not None else [seed + i for i in range(max(1, pr.seeds))]
    if not out or len(set(out)) != len(out) or any(s < 0 for s in out):
        raise ConfigError("seeds", out, "must be distinct non-negative integers, at least one")
    return out


def _train_cfg(
    task: str, pr: Preset, seed: int, shield: bool, tp: dict[str, Any], trainer: str
) -> Any:
    from opsrl.config import TrainConfig

    return TrainConfig(task=task, timesteps=pr.ppo_timesteps, seed=seed, shield=shield,
                       task_params=tp, trainer=trainer)  # fmt: skip


def member_dir(base: Path, seed: int, several: bool) -> Path:
    """A member's directory: ``base`` itself for one seed, else ``base/seed_<s>``."""
    return base / f"seed_{seed}" if several else base


def member_specs(
    out: Path, seeds: Sequence[int], ga_seeds: Sequence[int]
) -> dict[str, list[tuple[int | None, dict[str, Any]]]]:
    """Per agent of Table 4 its members ``(training seed or None, spec)``, in table order.

    The deterministic baselines have one member (seed None); PPO and shielded PPO one per
    training seed; the GA timelines one per GA seed. One seed keeps the single-seed layout
    (``out/ppo``, ``out/ga``); several: ``out/ppo/seed_<s>``, ``out/ga/seed_<s>``.
    """
    out = Path(out)
    many, many_ga = len(seeds) > 1, len(ga_seeds) > 1

    def tl(s: int) -> Path:
        return member_dir(out / "ga", s, many_ga) / "timeline.json"

    return {
        "heuristic": [(None, agent_spec("baseline", "heuristic"))],
        "GA timeline": [(s, agent_spec("timeline", tl(s))) for s in ga_seeds],
        "shielded GA timeline": [(s, agent_spec("timeline", tl(s), shield=True)) for s in ga_seeds],
        "PPO": [(s, agent_spec("ppo", member_dir(out / "ppo", s, many))) for s in seeds],
        "shielded PPO": [
            (s, agent_spec("ppo", member_dir(out / "shielded_ppo", s, many), shield=True))
            for s in seeds
        ],
        "random": [(None, agent_spec("baseline", "random"))],
    }


def _member_key(name: str, seed: int | None, n: int) -> str:
    """The part-name stem of one member: the agent's slug, ``-s<seed>`` when it has several."""
    return slug(name) if n == 1 or seed is None else f"{slug(name)}-s{seed}"


OLD_SCHEMA_DIR = "opsrl-compare-1"
"""Where an ``opsrl-compare/1`` directory's files are moved before it is recomputed."""


def _claim_out(out: Path, settings: dict[str, Any], log: Callable[[str], None] = print) -> None:
    """Make ``out`` this study's directory: new, empty, or a resumable one with equal settings.

    A directory of the single-seed schema ``opsrl-compare/1`` is not reused part by part (its
    parts have no per-seed rows): its files move to ``out/opsrl-compare-1/`` (kept, and
    still readable by ``opsrl report``) and everything is recomputed, with one message.
    """
    marker = out / "compare.json"
    if marker.exists():
        saved = json.loads(marker.read_text())
        if saved.get("schema") == "opsrl-compare/1":
            keep = out / OLD_SCHEMA_DIR
            if keep.exists():
                raise ConfigError("out", str(out), f"holds an opsrl-compare/1 compare and {keep}")
            entries = list(out.iterdir())
            keep.mkdir()
            for p in entries:
                p.rename(keep / p.name)
            log(f"{out} held a single-seed compare (opsrl-compare/1): moved to {keep}; "
                f"recomputing every part for {settings['schema']}")  # fmt: skip
        elif saved != settings:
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
    several: bool = False,
) -> dict[str, Any]:
    """The timeline GA search (paper Table 2) of one seed, resumed from its state file.

    One GA seed: part ``ga`` in ``out/ga``; several: ``ga-s<seed>`` in ``out/ga/seed_<s>``.
    """
    ga_cfg = _ga_cfg(task, pr, seed, task_params)
    make = functools.partial(_ga_run, out, ga_cfg, several)
    return _part(out, ga_part_name(seed, several), make, log)


def ga_part_name(seed: int, several: bool) -> str:
    """The GA part of ``seed``: ``ga`` for a single GA seed, else ``ga-s<seed>``."""
    return f"ga-s{seed}" if several else "ga"


def _ga_cfg(task: str, pr: Preset, seed: int, task_params: dict[str, Any]) -> GAConfig:
    return GAConfig(task=task, generations=pr.ga_generations, noise_seeds=pr.ga_noise_seeds,
                    seed=seed, task_params=dict(task_params))  # fmt: skip


def _ga_run(out: Path, ga_cfg: GAConfig, several: bool) -> dict[str, Any]:
    """Run (or resume from its state file) one GA seed: its part's data (untimed)."""
    ga_dir = member_dir(out / "ga", ga_cfg.seed, several)
    resume = (ga_dir / "ga_state.json").exists()
    pol = run_ga(ga_cfg, ga_dir, resume=resume, force=not resume)
    return {"fitness": pol.fitness, "interactions": pol.interactions, "history": pol.history,
            "config": ga_cfg.to_dict()}  # fmt: skip


Members = dict[str, list[tuple[int | None, dict[str, Any]]]]
"""Agent name -> its members ``(seed or None, spec)`` (:func:`member_specs`)."""
Evals = dict[tuple[str, str], list[tuple[int | None, dict[str, Any]]]]
"""``(agent, "<backend>-<ic>")`` -> per member ``(seed, evaluation part)``, members' order."""


def _evaluations(
    out: Path,
    t: Task,
    members: Members,
    pr: Preset,
    process_backends: bool,
    workers: int | None,
    log: Callable[[str], None],
) -> Evals:
    """Every member on demo and random ICs: default backend in-process, others in processes.

    Every member is evaluated on the same episodes (noise seeds / random ICs ``EVAL_SEED +
    i``), the pairing the statistics need.
    """
    evals: Evals = {}
    for name, ms in members.items():
        for ic in ("demo", "random"):
            where = f"{t.default_backend}-{ic}"
            evals[name, where] = [
                (s, _part(
                    out, f"eval-{_member_key(name, s, len(ms))}-{where}",
                    functools.partial(evaluate_agent, spec, t.name, ic, pr.episodes), log,
                ))
                for s, spec in ms
            ]  # fmt: skip
    if process_backends:
        ics = ("demo", "random") if pr.process_demo else ("random",)
        evals.update(
            process_evaluations(out, t, members, pr.process_episodes, workers, log, ics=ics)
        )
    return evals


def process_evaluations(
    out: Path,
    t: Task,
    members: Members,
    episodes: int,
    workers: int | None,
    log: Callable[[str], None],
    fn: str = EVAL_JOB,
    ics: Sequence[str] = ("demo", "random"),
) -> Evals:
    """Every member on the task's process backends, one fresh process (simulation) per job.

    ``episodes`` per member and IC set of ``ics``. The jobs run on :func:`opsrl.jobs.run_jobs`
    with the compare's parts as the cache, so a rerun skips finished evaluations and Ctrl-C
    stops the pool at once (finished parts kept). ``fn`` is the job function
    (:data:`EVAL_JOB`; ``fn(config)`` with the job's config).
    """
    jobs: dict[tuple[str, str], list[tuple[int | None, Job]]] = {}
    for pb in sorted(t.process_backends):
        for name, ms in members.items():
            for ic in ics:
                jobs[name, f"{pb}-{ic}"] = [
                    (s, Job(fn, {"spec": spec, "task": t.name, "ic": ic, "episodes": episodes,
                                 "backend": pb},
                            name=f"eval-{_member_key(name, s, len(ms))}-{pb}-{ic}"))
                    for s, spec in ms
                ]  # fmt: skip
    flat = [job for js in jobs.values() for _, job in js]
    res = _run_parts(out, flat, log, lambda d: f"{d['mean']:.4f} ({len(d['returns'])} episodes)",
                     workers=workers or max(1, min(len(flat), os.cpu_count() or 1)),
                     fresh_workers=True, progress=False)  # fmt: skip
    return {ident: [(s, res.results[j.key]) for s, j in js] for ident, js in jobs.items()}


def _results(
    out: Path,
    t: Task,
    preset: str,
    pr: Preset,
    seeds: list[int],
    ga_seeds: list[int],
    members: Members,
    trained: dict[str, dict[str, Any]],
    ga: dict[int, dict[str, Any]],
    evals: Evals,
) -> dict[str, Any]:
    """The results document (results.json) without the trace and this-call wall times."""
    ga0 = ga[ga_seeds[0]]
    agents: dict[str, dict[str, Any]] = {}
    ga_interactions = round(float(np.mean([g["interactions"] for g in ga.values()])))
    interactions = {"heuristic": 0, "random": 0, "GA timeline": ga_interactions,
                    "shielded GA timeline": ga_interactions, "PPO": trained["ppo"]["timesteps"],
                    "shielded PPO": trained["shielded_ppo"]["timesteps"]}  # fmt: skip
    for name, ms in members.items():
        agents[name] = {
            "interactions": interactions[name],
            "seeds": [s for s, _ in ms],
            "evaluations": {w: _summarise(ev) for (a, w), ev in evals.items() if a == name},
        }
    others = {w.rsplit("-", 1)[0] for _, w in evals} - {t.default_backend}
    backends = [t.default_backend, *sorted(others)]
    stats, verdicts = compare_statistics(agents, backends[0], seeds[0])
    return {
        "schema": SCHEMA,
        "task": t.name,
        "preset": preset,
        "preset_values": asdict(pr),
        "seed": seeds[0],
        "seeds": seeds,
        "ga_seeds": ga_seeds,
        "eval_seed": int(next(iter(members.values()))[0][1].get("eval_seed", EVAL_SEED)),
        "backends": backends,
        "agents": agents,
        "stats": stats,
        "verdicts": verdicts,
        "fig9": _fig9(out, seeds, ga_seeds, ga0, ga),
        "paper_table4": paper_table4(t),
        "wall_s": {
            "train-ppo": trained["ppo"]["wall_s"],
            "train-shielded_ppo": trained["shielded_ppo"]["wall_s"],
            "ga": sum(g["wall_s"] for g in ga.values()),
            **{
                f"evaluations-{b} (sum over processes)"
                if b in t.process_backends
                else f"evaluations-{b}": sum(
                    e["wall_s"]
                    for (_, w), evs in evals.items()
                    if w.startswith(f"{b}-")
                    for _, e in evs
                )
                for b in [t.default_backend, *sorted(t.process_backends)]
            },
        },
    }


def _fig9(
    out: Path, seeds: list[int], ga_seeds: list[int], ga0: dict[str, Any],
    ga: dict[int, dict[str, Any]],
) -> dict[str, Any]:  # fmt: skip
    """Fig. 9's curves: the first seed's (and its ratio), and every seed's for the band."""
    many = len(seeds) > 1
    curves = {n: [read_metrics(member_dir(out / n, s, many)) for s in seeds]
              for n in ("ppo", "shielded_ppo")}  # fmt: skip

    def ga_curve(g: dict[str, Any]) -> dict[str, Any]:
        return {"interactions": [h["interactions"] for h in g["history"]],
                "best_so_far": [h["best_so_far"] for h in g["history"]]}  # fmt: skip

    return {
        "ga": ga_curve(ga0),
        "PPO": curves["ppo"][0],
        "shielded PPO": curves["shielded_ppo"][0],
        "ratio": fig9_ratio(ga0, curves["ppo"][0]),
        "ratio_shielded": fig9_ratio(ga0, curves["shielded_ppo"][0]),
        "per_seed": {
            "seeds": seeds,
            "ga_seeds": ga_seeds,
            "ga": [ga_curve(ga[s]) for s in ga_seeds],
            "PPO": curves["ppo"],
            "shielded PPO": curves["shielded_ppo"],
        },
    }


def _summarise(parts: list[tuple[int | None, dict[str, Any]]]) -> dict[str, Any]:
    """One agent on one backend and IC set over its members: pooled numbers, per-seed arrays.

    ``returns`` / ``failed`` are ``(n_seeds, n_ics)`` lists (row = member, column = episode
    ``EVAL_SEED + j``); one member keeps its evaluation's own mean and std.
    """
    one = parts[0][1]
    returns = [[float(r) for r in p["returns"]] for _, p in parts]
    failed = [[f != "" for f in p["failures"]] for _, p in parts]
    flat = np.asarray(returns, dtype=np.float64)
    if len(parts) == 1:
        mean, std = one["mean"], one["std"]
    else:
        mean, std = float(flat.mean()), float(flat.std())
    iv_rate = None
    if one.get("interventions") is not None:
        iv = sum(sum(p["interventions"]) for _, p in parts)
        iv_rate = iv / max(1, sum(sum(p["lengths"]) for _, p in parts))
    return {
        "mean": mean,
        "std": std,
        "failure_rate": float(np.mean(failed)),
        "intervention_rate": iv_rate,
        "backend": one.get("backend"),
        "ic": one.get("ic"),
        "wall_s": sum(float(p.get("wall_s") or 0.0) for _, p in parts),
        "episodes": len(one["returns"]),
        "n_seeds": len(parts),
        "seeds": [s for s, _ in parts],
        "returns": returns,
        "failed": failed,
    }


PROFILE_TAUS = 51
"""Points of the performance profile's reward grid (min to max reward of the IC set)."""


def compare_statistics(
    agents: dict[str, dict[str, Any]], main_backend: str, seed: int, n_boot: int | None = None
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Statistics of every evaluation (:mod:`opsrl.studies.stats`) and the claims' verdicts.

    Per ``"<backend>-<ic>"``: one paired-bootstrap draw (``numpy.random.default_rng([seed,
    crc32(key)])``: the same config gives the same numbers) shared by every agent's mean and
    IQM, the probabilities of improvement (each agent over the heuristic, shielded PPO over
    PPO) and the performance profiles; each evaluation entry gains ``stats`` and ``spread``
    (in place). The verdicts (paper Sec. V.B, :data:`~opsrl.studies.stats.PAPER_CLAIMS`) are
    judged on the main backend with the same draws.

    Returns:
        ``(stats by key, verdicts)`` as JSON-able data.
    """
    import zlib

    from opsrl.studies import stats as st

    nb = st.N_BOOT if n_boot is None else n_boot
    keys = list(dict.fromkeys(w for a in agents.values() for w in a["evaluations"]))
    out: dict[str, Any] = {}
    scores_by: dict[str, dict[str, Any]] = {}
    fails_by: dict[str, dict[str, Any]] = {}
    draws: dict[str, st.Resamples] = {}
    for key in keys:
        evs = {a: d["evaluations"][key] for a, d in agents.items() if key in d["evaluations"]}
        scores = {a: np.asarray(e["returns"], dtype=np.float64) for a, e in evs.items()}
        fails = {a: np.asarray(e["failed"], dtype=bool) for a, e in evs.items()}
        rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
        rs = st.draw_resamples({a: v.shape for a, v in scores.items()}, rng, nb)
        for a, s in st.agent_stats(scores, fails, resamples=rs).items():
            evs[a]["stats"] = s.to_json()
            evs[a]["spread"] = st.seed_spread(scores[a])
        pairs = st.improvement_pairs(list(scores))
        poi = st.probabilities_of_improvement(scores, pairs, resamples=rs)
        allv = np.concatenate([v.ravel() for v in scores.values()])
        lo, hi = float(allv.min()), float(allv.max())
        if hi - lo < 1e-9:
            lo, hi = lo - 0.5, hi + 0.5
        taus = np.linspace(lo, hi, PROFILE_TAUS).tolist()
        prof = st.performance_profile(scores, taus, resamples=rs)
        out[key] = {
            "n_boot": nb,
            "improvement": [{"x": x, "y": y, **e.to_json()} for (x, y), e in poi.items()],
            "profile": {a: p.to_json() for a, p in prof.items()},
        }
        if key.startswith(f"{main_backend}-"):
            ic = key.removeprefix(f"{main_backend}-")
            scores_by[ic], fails_by[ic], draws[ic] = scores, fails, rs
    verdicts = st.judge_claims(st.PAPER_CLAIMS, scores_by, fails_by, resamples=draws)
    return out, [v.to_json() for v in verdicts]
