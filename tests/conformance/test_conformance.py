"""Every registered task passes the same checks (design.md, Extension and layering).

Parametrised over the registry: the two built-in tasks, the tiny test task registered by
this folder's conftest (tests/conformance/tiny_task.py), and any installed plugin. Per task:
Gymnasium's ``check_env`` and step determinism for every observation model, batched run equal
to single runs, observation -> summary round trip, shield synthesis and a shielded rollout
that never leaves the winning region, ``opsrl train`` / ``opsrl evaluate`` in process.
"""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import opsrl  # noqa: F401  (registers the Gymnasium ids)
from opsrl.cli import main
from opsrl.envs.core import BatchCore
from opsrl.envs.env import OpsEnv
from opsrl.shields.synthesis import synthesize
from opsrl.tasks.base import get_task, task_names
from opsrl.tasks.observation import resolve_scale

pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space.*")

TASKS = task_names()
MODELS = [(t, m) for t in TASKS for m in get_task(t).observations.models]
STEPS = 25


def test_the_tiny_task_is_registered():
    assert {"stationkeep", "leo", "battery"} <= set(TASKS)


@pytest.mark.parametrize("task,obs_model", MODELS)
def test_check_env_and_determinism(task, obs_model):
    env = OpsEnv(task, obs_model=obs_model)
    check_env(env, skip_render_check=True)  # includes Gymnasium's step-determinism check
    assert env.observation_space.shape == (get_task(task).obs_dims[obs_model],)
    acts = np.random.default_rng(0).integers(env.action_space.n, size=STEPS)
    runs = []
    for _ in range(2):
        e = OpsEnv(task, obs_model=obs_model)
        obs, _ = e.reset(seed=11)
        rows = [obs]
        for a in acts:
            obs, r, term, trunc, _ = e.step(a)
            rows.append(np.append(obs, r))
            if term or trunc:
                break
        runs.append(np.concatenate(rows))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_ids(task):
    t = get_task(task)
    assert t.env_ids, f"task {task!r} declares no Gymnasium id"
    for env_id in t.env_ids:
        assert env_id.id in gymnasium.registry
        if (env_id.backend or t.default_backend) in t.process_backends:
            continue  # one simulation per process (Basilisk): tests/integration
        env = gymnasium.make(env_id.id)
        assert env.unwrapped.task.name == task
        if env_id.vector:
            venv = gymnasium.make_vec(env_id.id, 2, vectorization_mode="vector_entry_point")
            assert venv.observation_space.shape[0] == 2


@pytest.mark.parametrize("task", TASKS)
def test_batched_equals_single_runs(task):
    n, seed = 3, 5
    t = get_task(task)
    acts = np.random.default_rng(2).integers(t.n_modes, size=(STEPS, n))
    core = BatchCore(task, n, autoreset=False)
    core.seed([seed + i for i in range(n)])
    first = core.reset()
    batched = [core.step(a) for a in acts]
    for i in range(n):
        env = OpsEnv(task)
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(obs, first[i])
        for a, out in zip(acts[:, i], batched, strict=True):
            obs, r, term, trunc, _ = env.step(a)
            np.testing.assert_array_equal(obs, out.obs[i])
            assert r == out.reward[i] and term == out.terminated[i]
            if term or trunc:
                break


def _rollout_states(task, n=16, steps=STEPS, seed=0):
    core = BatchCore(task, n)
    core.seed(list(range(seed, seed + n)))
    core.reset()
    rng = np.random.default_rng(seed)
    states = [core.state]
    for _ in range(steps):
        core.step(rng.integers(core.task.n_modes, size=n))
        states.append(core.state)
    return core, states


@pytest.mark.parametrize("task", TASKS)
def test_observation_summary_round_trip(task):
    """Every model's inverse gives back the backend's summary (to float32 rounding), and it
    covers every variable the task's shield abstraction reads."""
    t = get_task(task)
    keys = {r.key for r in t.observations.readouts}
    assert {v.key for v in t.safety_model().abstraction.variables} <= keys
    core, states = _rollout_states(task)
    for state in states:
        summary = core.backend.summary(state)
        for model in t.observations.models:
            obs = core.backend.observe(state, model)
            assert obs.dtype == np.float32 and obs.shape == (core.n_envs, t.obs_dims[model])
            back = t.obs_summary(obs, model, core.params)
            assert set(back) == keys
            # float32 resolution of the largest physical value the observation holds
            atol = 16 * np.finfo(np.float32).eps * np.max(np.abs(obs) * _scales(t, model, core))
            for k in keys:
                want = np.asarray(summary[k], dtype=float)
                np.testing.assert_allclose(
                    back[k], want, rtol=1e-5, atol=atol, err_msg=f"{model}: {k}"
                )


def _scales(t, model, core):
    """(dim,) scale of every observation column (what a column's value is multiplied by)."""
    sizes = {q.name: q.size for q in t.observations.quantities}
    cols = []
    for f in t.observations.models[model]:
        lo, hi = f.components or (0, sizes[f.quantity])
        cols += [resolve_scale(f.scale, core.params)] * (hi - lo if f.reduce == "none" else 1)
    return np.array(cols)


@pytest.mark.parametrize("task", TASKS)
def test_shield_synthesis_and_shielded_rollout(task):
    """The synthesised lambda = 1 shield keeps random modes inside the winning region: no
    failure and no exit from a winning state (the safety model holds on the simulator)."""
    shield, _, _ = synthesize(get_task(task).safety_model(), 1.0)
    win = shield.value >= 1.0
    assert win.any() and not win.all()
    n = 32
    core = BatchCore(task, n, shield=shield, autoreset=False)
    core.seed(list(range(n)))
    core.reset()
    rng = np.random.default_rng(1)
    s = shield.classify(core.summary())
    alive = np.ones(n, dtype=bool)
    for _ in range(min(core.max_steps, 60)):
        out = core.step(rng.integers(core.task.n_modes, size=n))
        s_next = shield.classify(out.info)
        started_winning = alive & win[s]
        assert not np.any(started_winning & out.terminated), "a shielded failure"
        assert not np.any(started_winning & ~win[s_next]), "left the winning region"
        alive &= ~(out.terminated | out.truncated)
        s = s_next
    assert np.all(core.action_masks().sum(axis=1) >= 1)


@pytest.mark.parametrize("task", TASKS)
def test_cli_train_and_evaluate(task, tmp_path, capsys):
    """``opsrl train`` and ``opsrl evaluate`` (the CLI's entry function, in process)."""
    run = tmp_path / "run"
    args = ["train", "--task", task, "--timesteps", "2048", "--n-envs", "4", "--seed", "1"]
    assert main([*args, "--out", str(run), "--no-progress"]) == 0
    assert (run / "checkpoint.safetensors").exists() and not (run / "model.zip").exists()
    res = tmp_path / "eval.json"
    assert main(["evaluate", "--run", str(run), "--episodes", "3", "--json", str(res)]) == 0
    d = json.loads(res.read_text())
    assert d["task"] == task and len(d["returns"]) == 3
    for policy in ("heuristic", "random"):
        assert main(["evaluate", "--task", task, "--policy", policy, "--episodes", "2"]) == 0
    assert main(["evaluate", "--task", task, "--obs-model", "nope", "--episodes", "2"]) == 2
    assert task in capsys.readouterr().out
