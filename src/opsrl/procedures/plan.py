"""``opsrl plan``: propagate a policy from a start state with the ground simulator (paper Fig. 5).

The agent decides at each decision interval from the simulator's observation, as it would on
board (Fig. 4), but ahead of time: the simulator (:class:`~opsrl.envs.core.BatchCore`, N = 1,
auto-reset off) carries the state forward, the post-posed shield (when the policy runs behind
one) replaces unsafe modes, and every interval's mode, override and predicted state summary
becomes one decision of the procedure (:mod:`.procedure`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.agents.policy import BASELINES, Policy, baseline_policy
from opsrl.envs.core import BatchCore
from opsrl.procedures.start import Start
from opsrl.tasks.base import ConfigError, Params, Task, get_task

MAX_HORIZON = 100_000
"""Most decisions planned at once (about 200 days of LEO decisions)."""


@dataclass
class PolicySpec:
    """A policy with what it runs with.

    Attributes:
        policy: the agent (any :class:`~opsrl.agents.policy.Policy`).
        task: the task name.
        obs_model: the observation model it reads.
        shield: the runtime shield it runs behind (None: unshielded).
        task_params: parameter overrides it was trained with (a run's ``task_params``).
        info: plain-data description stored in the procedure (kind, source, shield).
    """

    policy: Policy
    task: str
    obs_model: str
    shield: Any = None
    task_params: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)


def shield_for(task: str, shield_file: str | None, lam: float | None) -> tuple[Any, dict[str, Any]]:
    """The runtime shield (file, default lambda-shield, or None) and its description."""
    if shield_file:
        from opsrl.envs.shield_workflow import task_shield_from_file

        return task_shield_from_file(shield_file, task), {"kind": "file", "file": shield_file}
    if lam is None:
        return None, {"kind": "none"}
    from opsrl.envs.shielding import default_shield

    return default_shield(task, lam), {"kind": "default", "lambda": float(lam)}


def policy_from_run(run: Path) -> PolicySpec:
    """A run directory's PPO policy, behind the shield its ``config.yaml`` names (if any)."""
    from opsrl.agents.trainers import load_run

    loaded = load_run(Path(run))
    cfg = loaded.cfg
    lam = cfg.shield_lambda if cfg.shield else None
    shield, sinfo = shield_for(cfg.task, cfg.shield_file, lam)
    name = f"{'shielded ' if shield is not None else ''}ppo ({run})"
    policy = loaded.policy
    policy.name = name
    return PolicySpec(
        policy,
        cfg.task,
        cfg.obs_model,
        shield,
        dict(cfg.task_params),
        {"kind": "ppo", "name": name, "source": str(run), "shield": sinfo},
    )


def policy_named(
    name: str,
    task: str,
    obs_model: str = "ldr",
    shield_lambda: float | None = None,
    shield_file: str | None = None,
    seed: int = 0,
) -> PolicySpec:
    """A baseline (``heuristic``, ``random``, ``always-science``), optionally shielded."""
    if name not in BASELINES:
        raise ConfigError("policy", name, f"choose one of {list(BASELINES)}")
    t = get_task(task)
    t.check_obs_model(obs_model)
    shield, sinfo = shield_for(t.name, shield_file, shield_lambda)
    policy = baseline_policy(name, t.n_modes, seed, task=t.name, obs_model=obs_model)
    return PolicySpec(
        policy, t.name, obs_model, shield, {}, {"kind": name, "name": name, "shield": sinfo}
    )


def policy_from_timeline(
    path: Path, shield_lambda: float | None = None, shield_file: str | None = None
) -> PolicySpec:
    """A GA timeline file (``opsrl-timeline/1``) as an open-loop policy, optionally shielded."""
    from opsrl.agents.timeline_ga import load_timeline

    tl = load_timeline(Path(path))
    shield, sinfo = shield_for(tl.task, shield_file, shield_lambda)
    overrides = dict(tl.config.get("task_params", {}) or {})
    return PolicySpec(
        tl,
        tl.task,
        "ldr",
        shield,
        overrides,
        {"kind": "timeline", "name": tl.name, "source": str(path), "shield": sinfo},
    )


def horizon_decisions(horizon: str | int, params: Params) -> int:
    """Decisions of a horizon: an integer, or ``<k>orbits`` (ceil(k T_orbit / decision_dt_s)).

    Raises:
        ConfigError: not a positive count, or more than :data:`MAX_HORIZON`.
    """
    text = str(horizon).strip()
    dt = float(getattr(params, "decision_dt_s", math.nan))
    if text.endswith("orbits") or text.endswith("orbit"):
        k_text = text.removesuffix("s").removesuffix("orbit")
        try:
            k = float(k_text)
        except ValueError as e:
            raise ConfigError("horizon", horizon, "expected N or <k>orbits, e.g. 3orbits") from e
        period = getattr(params, "orbit_period_s", None)
        if period is None and hasattr(params, "mean_motion_rad_s"):
            period = 2.0 * math.pi / float(params.mean_motion_rad_s)
        if period is None or not math.isfinite(dt):
            raise ConfigError("horizon", horizon, "this task has no orbit period; give N")
        if not (math.isfinite(k) and k > 0):
            raise ConfigError("horizon", horizon, "the number of orbits must be > 0")
        n = math.ceil(k * float(period) / dt - 1e-9)
    else:
        try:
            n = int(text)
        except ValueError as e:
            raise ConfigError("horizon", horizon, "expected N or <k>orbits, e.g. 3orbits") from e
    if not 1 <= n <= MAX_HORIZON:
        raise ConfigError("horizon", horizon, f"must be 1..{MAX_HORIZON:,} decisions")
    return n


@dataclass
class Trace:
    """One propagated timeline (lists of plain numbers, one entry per decision).

    ``summary[key]`` holds ``len(modes) + 1`` values: the start, then each interval's end.
    """

    modes: list[int]
    proposed: list[int]
    intervened: list[bool]
    reward: list[float]
    summary: dict[str, list[float]]
    failure: str = ""


def propagate(
    task: Task,
    start: Start,
    n: int,
    policy: Policy | None = None,
    modes: list[int] | None = None,
    obs_model: str = "ldr",
    shield: Any = None,
    backend: str | None = None,
) -> Trace:
    """Simulate one spacecraft from ``start`` for ``n`` decisions (closed or open loop).

    Args:
        task: the task.
        start: the start state (its ``params`` are the simulation's).
        n: decisions.
        policy: closed loop: the agent acting on the simulator's observations.
        modes: open loop instead: the mode of each decision (a replay).
        obs_model: the observation model the policy reads.
        shield: a runtime shield applied before each step (closed loop only, normally).
        backend: the task backend (None: its default).

    Returns:
        The :class:`Trace`; it stops early at a failure (the episode would end there).
    """
    if (policy is None) == (modes is None):
        raise ValueError("give exactly one of policy and modes")
    core = BatchCore(
        task, 1, obs_model=obs_model, params=start.params, backend=backend,
        autoreset=False, shield=shield,
    )  # fmt: skip
    core.seed([0])
    obs = core.reset(ics=[start.ic])
    summary = {k: [float(np.asarray(v).reshape(-1)[0])] for k, v in core.summary().items()}
    tr = Trace([], [], [], [], summary)
    for i in range(n):
        a = policy.act(obs, core.t.copy()) if policy is not None else [modes[i]]  # type: ignore[index]
        out = core.step(np.asarray(a).reshape(1))
        tr.proposed.append(int(np.asarray(a).reshape(-1)[0]))
        tr.modes.append(int(out.info["mode"][0]))
        tr.intervened.append(bool(out.info["shield_intervened"][0]))
        tr.reward.append(float(out.reward[0]))
        for k in tr.summary:
            tr.summary[k].append(float(np.asarray(out.info[k]).reshape(-1)[0]))
        obs = out.obs
        if out.terminated[0]:
            tr.failure = str(core.failure_names(out.failure)[0])
            break
    return tr


def plan(
    spec: PolicySpec,
    start: str,
    horizon: str | int,
    backend: str | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Plan a procedure: the closed-loop propagation of ``spec`` from ``start`` (Fig. 5).

    Args:
        spec: the policy and what it runs with (:func:`policy_from_run`, ...).
        start: an IC preset (``demo``, ``random``) or a start-state file.
        horizon: decisions, or ``<k>orbits``.
        backend: the ground simulator (None: the task's default, e.g. the LEO surrogate).
        seed: seeds a ``random`` start.

    Returns:
        The ``opsrl-procedure/1`` document (:mod:`.procedure`).
    """
    from opsrl.procedures.limits import task_limits
    from opsrl.procedures.procedure import build
    from opsrl.procedures.start import resolve_start

    task = get_task(spec.task)
    backend = backend or task.default_backend
    if backend not in task.backends:
        raise ConfigError("backend", backend, f"task {task.name!r} has {sorted(task.backends)}")
    params = task.params_type.nominal().replace(**spec.task_params)
    st = resolve_start(task, start, params, seed)
    n = horizon_decisions(horizon, st.params)
    tr = propagate(
        task, st, n, policy=spec.policy, obs_model=spec.obs_model, shield=spec.shield,
        backend=backend,
    )  # fmt: skip
    return build(
        task,
        tr,
        st,
        task_limits(task, st.params),
        backend=backend,
        obs_model=spec.obs_model,
        task_params=spec.task_params,
        policy=spec.info,
    )
