"""The plug-in task reaches the fast path and the studies (issue 19).

The tiny task (tests/conformance/tiny_task.py; no file under ``src/`` names it) declares a
functional form and study presets, so it trains with ``--trainer jax`` (one seed and
several), runs ``opsrl compare --preset quick`` and a quick robustness study on its own
budgets, and is planned from and exported like the built-in tasks. A task that declares
neither is refused by name.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from opsrl.agents.jax_envs import make_jax_env
from opsrl.cli import main
from opsrl.studies import compare as cmp
from opsrl.tasks import base
from opsrl.tasks.base import ConfigError, get_task, register_task
from opsrl.xp import jax_numpy
from tests.conformance.tiny_task import BatteryBackend, BatteryParams, BatteryState, make_task

jnp = jax_numpy()
import jax  # noqa: E402  (after jax_numpy() enabled float64)

ROOT = Path(__file__).resolve().parents[2]
TASK = "battery"  # registered by this folder's conftest
SMALL = {"n_envs": 4, "n_steps": 16, "n_minibatches": 2, "n_epochs": 2, "timesteps": 128}


def jax_args(tmp_path: Path) -> list[str]:
    """``--trainer jax`` at a tiny size (two updates of 4 x 16 decisions)."""
    cfg = tmp_path / "small.yaml"
    cfg.write_text("".join(f"{k}: {v}\n" for k, v in SMALL.items()))
    return ["--trainer", "jax", "--config", str(cfg)]


def test_functional_form_equals_the_backend():
    """Same states, modes and noise: the jitted step equals the numpy backend's."""
    p = BatteryParams()
    env = make_jax_env(TASK, p, "ldr")
    assert (env.task, env.n_modes, env.obs_dim, env.max_steps) == (TASK, 2, 2, 50)
    s, obs = jax.jit(env.sample, static_argnums=1)(jax.random.PRNGKey(0), 4000)
    c = np.asarray(s.stored_charge_wh)
    assert c.min() >= p.min_start_charge_wh and c.max() <= p.battery_capacity_wh
    assert set(np.unique(np.asarray(s.target))) == {0.0, 1.0}
    ref = BatteryBackend(p, 6)
    state = BatteryState(np.array([0.5, 2.0, 5.0, 9.5, 10.0, 3.0]), np.array([1.0, 0, 1, 0, 1, 1]))
    js = BatteryState(*(jnp.asarray(a) for a in state))
    rng = np.random.default_rng(0)
    step = jax.jit(env.step)
    for _ in range(4):
        modes, noise = rng.integers(0, 2, 6), rng.standard_normal((6, 1))
        js, jobs, reward, failure = step(js, jnp.asarray(modes), jnp.asarray(noise))
        state, out = ref.step(state, modes, noise, "ldr")
        np.testing.assert_array_equal(np.asarray(js.stored_charge_wh), state.stored_charge_wh)
        np.testing.assert_array_equal(np.asarray(reward), out.reward)
        np.testing.assert_array_equal(np.asarray(failure), out.failure)
        np.testing.assert_array_equal(np.asarray(jobs), out.obs)
        assert env.summary(js).keys() == ref.summary(state).keys()
    demo = make_jax_env(TASK, p.replace(ic="demo"), "charge").sample(jax.random.PRNGKey(1), 3)[1]
    np.testing.assert_allclose(np.asarray(demo), 0.5)  # 5 Wh of 10


def test_trains_with_trainer_jax_and_exports(tmp_path, capsys):
    one, two = tmp_path / "one", tmp_path / "two"
    jax_cfg = jax_args(tmp_path)
    assert main(["train", "--task", TASK, *jax_cfg, "--out", str(one), "--no-progress"]) == 0
    res = json.loads((one / "results.json").read_text())
    assert res["trainer"] == "jax" and res["num_timesteps"] == 128
    argv = ["train", "--task", TASK, *jax_cfg, "--seeds", "0-1", "--shield", "--no-progress"]
    assert main([*argv, "--out", str(two)]) == 0
    res = json.loads((two / "results.json").read_text())
    assert [m["seed"] for m in res["members"]] == [0, 1]
    for run in (one, two / "seed_1"):
        npz = tmp_path / f"{run.name}.npz"
        assert main(["export", "--run", str(run), "--out", str(npz)]) == 0
        assert np.load(npz)  # plain arrays
        ev = tmp_path / f"{run.name}.json"
        assert main(["evaluate", "--run", str(run), "--episodes", "2", "--json", str(ev)]) == 0
        assert json.loads(ev.read_text())["task"] == TASK
    assert TASK in capsys.readouterr().out


def test_plan_on_the_tiny_task(tmp_path):
    """``opsrl plan`` (the task's start-state format, decision_dt_s) from a policy and a run."""
    proc = tmp_path / "proc"
    argv = ["plan", "--task", TASK, "--policy", "heuristic", "--horizon", "20"]
    assert main([*argv, "--out", str(proc)]) == 0
    doc = json.loads((proc / "procedure.json").read_text())
    assert doc["task"] == TASK and 1 <= len(doc["decisions"]) <= 20
    assert doc["start"]["stored_charge_wh"] == BatteryParams().demo_charge_wh
    run = tmp_path / "run"
    args = ["train", "--task", TASK, "--timesteps", "256", "--n-envs", "4", "--no-progress"]
    assert main([*args, "--out", str(run)]) == 0
    assert main(["plan", "--run", str(run), "--horizon", "10", "--out", str(tmp_path / "p2")]) == 0


def test_compare_quick_uses_the_task_budget(tmp_path):
    assert cmp.preset_for(TASK, "quick") == get_task(TASK).presets.compare["quick"]
    out = tmp_path / "cmp"
    assert main(["compare", "--task", TASK, "--preset", "quick", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["task"] == TASK and res["preset_values"]["ppo_timesteps"] == 2048
    assert set(res["agents"]) >= {"heuristic", "PPO", "shielded PPO", "GA timeline"}
    assert res["paper_table4"] == {}
    assert main(["compare", "--task", TASK, "--preset", "paper", "--out", str(tmp_path)]) == 2


def test_quick_robustness_study_in_worker_processes(tmp_path):
    """The study's jobs run in fresh processes: the task comes from an entry point there."""
    dist = tmp_path / "site" / "opsrl_battery_plugin-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: opsrl-battery\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[opsrl.tasks]\nbattery_plugin = tests.conformance.tiny_task:make_plugin_task\n"
    )
    path = os.pathsep.join([str(tmp_path / "site"), str(ROOT / "src"), str(ROOT)])
    env = {**os.environ, "PYTHONPATH": path}
    out = tmp_path / "rob"
    code = (
        "from opsrl.studies.robustness import Preset, robustness; from pathlib import Path; "
        "robustness('battery_plugin', Preset(points=2, samples=2, ppo_timesteps=256, "
        f"ga_generations=1), Path({str(out)!r}), workers=2, progress=False)"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900
    )
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((out / "results.json").read_text())
    assert res["task"] == "battery_plugin" and "basilisk" not in res
    assert set(res["agents"]) == {"heuristic", "GA timeline", "PPO", "shielded PPO"}
    pts = res["agents"]["heuristic"]["points"]
    assert {(q["science_cost_wh"], q["charge_rate_wh"]) for q in pts} == {
        (1.0, 2.0),
        (1.0, 4.0),
        (3.0, 2.0),
        (3.0, 4.0),
    }
    assert (out / "fig12.png").exists()


@pytest.fixture
def bare_task():
    """The tiny task without a functional form or presets, as a task of a plain package."""
    register_task(
        "battery_bare",
        lambda: dataclasses.replace(make_task("battery_bare"), functional=None, presets=None),
    )
    yield "battery_bare"
    base._REGISTERED.pop("battery_bare", None)
    base._LOADED.pop("battery_bare", None)


def test_a_task_without_them_is_refused_by_name(bare_task, tmp_path):
    with pytest.raises(ConfigError, match=r"battery_bare.*functional form") as e:
        make_jax_env(bare_task, BatteryParams())
    assert e.value.field == "trainer"
    with pytest.raises(ConfigError, match=r"battery_bare.*no study presets"):
        cmp.preset_for(bare_task, "quick")
    from opsrl.studies import robustness

    with pytest.raises(ConfigError, match="battery_bare"):
        robustness.grid(bare_task, 2)
    argv = ["train", "--task", bare_task, *jax_args(tmp_path), "--out", str(tmp_path / "r")]
    assert main(argv) == 2
