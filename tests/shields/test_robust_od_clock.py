"""The od_clock abstraction: the on-board fix clock, and a robust shield over J2 x Q 0.1x-100x.

Over the full Table 5 range the default abstraction has an empty robust winning region (the
hidden estimation error leaves the bound at 100x J2); the fix clock bounds it, so the fixed
OD-burn-science cycle is a winning strategy and always-science behind the robust shield never
fails at 100x J2 (where the nominal shield fails every demonstration episode).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from opsrl.cli import main
from opsrl.envs.core import BatchCore
from opsrl.envs.shield_workflow import synthesize_file, task_shield_from_file, variant_model
from opsrl.envs.shielding import default_shield
from opsrl.shields.shieldfile import dump_document
from opsrl.tasks.stationkeep import dynamics
from opsrl.tasks.stationkeep.params import StationkeepParams
from opsrl.tasks.stationkeep.shield import next_labels_clock
from opsrl.tasks.stationkeep.task import BatchState, StationkeepBackend

SCI, OD, BURN = dynamics.SCIENCE, dynamics.ORBIT_DETERMINATION, dynamics.ORBIT_CONTROL
CYCLE = (OD, BURN, SCI)
P = StationkeepParams()
SIGMA_P0 = math.sqrt(3 * P.p0_pos_km2)  # 17.32 km: the initial estimate's fix
SIGMA_POST = math.sqrt(3 * P.p_post_od_pos_km2)  # 0.387 km: after an orbit determination


@pytest.mark.parametrize("array", ["numpy", "jax"])
def test_fix_clock_counts_decisions_since_the_last_converged_od(array: str) -> None:
    if array == "jax":
        pytest.importorskip("jax")
    be = StationkeepBackend(P, 2, array=array)
    ic = P.demonstration_ic()
    bare0 = dynamics.StationkeepState(*(np.asarray(a)[None] for a in (ic.x_true, ic.x_ref, ic.x_est,
                                                                     P.p0_diag)))  # fmt: skip
    state = be.initial_state([ic, ic])
    # spacecraft 1: an estimate 60 km off the truth, outside the filter's 50 km limit
    x_est = state.x_est.copy()
    x_est[1, :3] = state.x_true[1, :3] + np.array([60.0, 0.0, 0.0])
    state = state._replace(x_est=x_est)
    summ = be.summary(state)
    np.testing.assert_array_equal(summ["decisions_since_fix"], [0.0, 0.0])
    np.testing.assert_allclose(summ["fix_sigma_pos_km"], [SIGMA_P0, SIGMA_P0])
    ages, fixes = [], []
    for mode in (SCI, OD, BURN, SCI, SCI, OD):
        state, out = be.step(state, np.array([mode, mode]), np.zeros((2, 6)), "ldr")
        assert isinstance(state, BatchState)
        summ = be.summary(state)
        ages.append(summ["decisions_since_fix"].tolist())
        fixes.append(summ["fix_sigma_pos_km"].tolist())
    # spacecraft 0: reset by both converged ODs; spacecraft 1: its ODs never converge
    assert [a[0] for a in ages] == [1, 0, 1, 2, 3, 0]
    assert [a[1] for a in ages] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose([f[0] for f in fixes], [SIGMA_P0] + [SIGMA_POST] * 5)
    np.testing.assert_allclose([f[1] for f in fixes], [SIGMA_P0] * 6)
    # a bare dynamics state (the JAX trainer's) steps without the clock and comes back bare
    bare, _ = StationkeepBackend(P, 1, array=array).step(bare0, np.array([OD]), np.zeros((1, 6)),
                                                          "ldr")  # fmt: skip
    assert type(bare) is dynamics.StationkeepState
    assert "decisions_since_fix" not in be.summary(bare)


def test_fix_clock_restarts_with_each_episode() -> None:
    core = BatchCore("stationkeep", 2, ic="demo", backend="numpy", n_decisions=3)
    core.seed([0, 1])
    core.reset()
    for _ in range(3):
        out = core.step(np.array([SCI, SCI]))
    assert out.truncated.all()  # the episodes ended and were reset in the same step
    np.testing.assert_array_equal(out.info["decisions_since_fix"], [3.0, 3.0])
    np.testing.assert_array_equal(core.summary()["decisions_since_fix"], [0.0, 0.0])


def test_od_clock_declared_rules() -> None:
    def cur(ctrl: str, clock: str, fix: str) -> dict[str, str]:
        return {"ctrl": ctrl, "clock": clock, "fix": fix}

    fresh, stale = cur("nominal", "t2", "od"), cur("nominal", "stale", "od")
    assert next_labels_clock("ctrl", fresh, BURN) == {"small"}
    assert next_labels_clock("clock", fresh, OD) == {"t0"}
    assert next_labels_clock("clock", fresh, SCI) == {"t3"}
    assert next_labels_clock("ctrl", fresh, SCI) == {"nominal", "high"}
    for mode in (SCI, OD, BURN):  # an old fix: the hidden error is unbounded
        assert "failure" in next_labels_clock("ctrl", stale, mode)
    assert next_labels_clock("clock", stale, OD) == {"t0", "stale"}  # may not converge
    initial = cur("high", "t0", "coarse")
    assert next_labels_clock("fix", initial, OD) == {"od"}
    assert "failure" not in next_labels_clock("ctrl", initial, OD)
    m = variant_model("stationkeep", "od_clock")
    assert m.abstraction.n_states == 3 * 5 * 2 + 1
    assert (
        variant_model("stationkeep", None).abstraction == default_shield("stationkeep").abstraction
    )


@pytest.fixture(scope="module")
def robust_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    res = synthesize_file(task="stationkeep", abstraction="od_clock", episodes=24, steps=100,
                          robust={"j2_scale": (0.1, 100.0), "q_scale": (0.1, 100.0)})  # fmt: skip
    path = tmp_path_factory.mktemp("robust") / "robust.json"
    path.write_text(dump_document(res.document))
    return path


def _cycle_states(shield: object, j2: float, q: float) -> list[tuple[int, int]]:
    """(abstract state, cycle mode) along the fixed cycle from the demonstration IC."""
    core = BatchCore("stationkeep", 4, ic="demo", autoreset=False, j2_scale=j2, q_scale=q)
    core.seed([11, 12, 13, 14])
    core.reset()
    seen = []
    for t in range(100):
        s = shield.classify(core.summary())  # type: ignore[attr-defined]
        mode = CYCLE[t % 3]
        seen += [(int(x), mode) for x in s]
        out = core.step(np.full(4, mode))
        assert not out.terminated.any()
    return seen


def test_robust_region_holds_the_safe_cycle_and_the_demo_start(robust_file: Path) -> None:
    doc = json.loads(robust_file.read_text())
    assert doc["source"]["abstraction"] == "od_clock"
    shield = task_shield_from_file(robust_file, "stationkeep")
    ab = shield.abstraction
    win = shield.value >= 1.0
    assert 0 < win.sum() < ab.n_states - 1
    assert win[ab.state_index(ctrl="high", clock="t0", fix="coarse")]  # the demo IC's start
    for clock in ("t3", "stale"):  # an old fix bounds nothing at 100x J2
        for ctrl in ("small", "nominal", "high"):
            assert not win[ab.state_index(ctrl=ctrl, clock=clock, fix="od")]
    for j2, q in ((0.1, 0.1), (0.1, 100.0), (100.0, 0.1), (100.0, 100.0), (1.0, 1.0)):
        for s, mode in _cycle_states(shield, j2, q):
            assert win[s], (j2, q, ab.state_names[s])
            assert shield.allowed[s, mode], (j2, q, ab.state_names[s], mode)


@pytest.mark.parametrize("q", [0.1, 100.0])
def test_behind_the_robust_shield_nothing_fails_at_100x_j2(robust_file: Path, q: float) -> None:
    """Random modes and always-science, demonstration and random ICs on held-out seeds."""
    shield = task_shield_from_file(robust_file, "stationkeep")
    for ic, policy in (("demo", "science"), ("random", "random"), ("random", "science")):
        n = 48
        core = BatchCore("stationkeep", n, ic=ic, autoreset=False, shield=shield, j2_scale=100.0,
                         q_scale=q)  # fmt: skip
        core.seed([2_000_000 + i for i in range(n)])
        core.reset()
        start_ok = shield.value[shield.classify(core.summary())] >= 1.0
        assert start_ok.mean() > 0.9
        rng = np.random.default_rng(7)
        alive = np.ones(n, dtype=bool)
        for _ in range(100):
            modes = rng.integers(3, size=n) if policy == "random" else np.zeros(n, dtype=int)
            out = core.step(modes)
            assert not (out.terminated & alive & start_ok).any(), (ic, policy)
            alive &= ~out.terminated
            inside = shield.value[shield.classify(out.info)] >= 1.0
            assert inside[alive & start_ok].all()
    # the same always-science episodes behind the nominal shield fail
    core = BatchCore("stationkeep", 8, ic="demo", autoreset=False, j2_scale=100.0, q_scale=q,
                     shield=default_shield("stationkeep"))  # fmt: skip
    core.seed(list(range(8)))
    core.reset()
    failed = np.zeros(8, dtype=bool)
    for _ in range(100):
        failed |= core.step(np.zeros(8, dtype=int)).terminated
    assert failed.any()


def test_evaluate_behind_the_robust_file_from_the_cli(robust_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", "always-science", "--ic", "demo", "--episodes", "4",
                 "--shield-file", str(robust_file), "--param", "j2_scale=100",
                 "--json", str(out)]) == 0  # fmt: skip
    res = json.loads(out.read_text())
    assert res["failure_rate"] == 0.0 and res["lengths"] == [100] * 4


def test_robustness_study_runs_always_science_behind_the_robust_file(
    robust_file: Path, tmp_path: Path
) -> None:
    from opsrl.studies.robustness import Preset, robustness

    specs = {
        "always-science behind robust.json": {"kind": "baseline", "arg": "always-science",
                                              "shield": False, "shield_file": str(robust_file)},
        "shielded always-science": {"kind": "baseline", "arg": "always-science", "shield": True},
    }  # fmt: skip
    res = robustness("stationkeep", Preset(points=2, samples=3), tmp_path / "rob", specs=specs,
                     workers=1, progress=False)  # fmt: skip
    robust = res.agents["always-science behind robust.json"]
    assert {(p["j2_scale"], p["q_scale"]) for p in robust.points} == {
        (0.1, 0.1), (0.1, 100.0), (100.0, 0.1), (100.0, 100.0)}  # fmt: skip
    assert all(p["failure_rate"] == 0.0 for p in robust.points)
    assert robust.share_failing_points == 0.0
    assert res.agents["shielded always-science"].share_failing_points >= 0.25


@pytest.mark.parametrize("abstraction", [None, "od_timer"])
def test_without_the_fix_clock_the_robust_region_is_empty(abstraction: str | None) -> None:
    """README: sigma bins alone cannot bound the hidden error over J2 x Q 0.1x-100x."""
    res = synthesize_file(task="stationkeep", abstraction=abstraction, episodes=24, steps=100,
                          robust={"j2_scale": (0.1, 100.0), "q_scale": (0.1, 100.0)})  # fmt: skip
    assert not any(st["value"] == 1.0 for st in res.document["states"])


def test_jax_trainer_trains_behind_the_robust_shield_file(
    robust_file: Path, tmp_path: Path
) -> None:
    """trainer: jax with the od_clock shield file: its jitted lookup equals the numpy shield on
    clock summaries, and training at 100x J2 never runs a mode the shield disallows."""
    pytest.importorskip("jax")
    import pandas as pd

    from opsrl.agents import jax_envs, jax_ppo
    from opsrl.config import TrainConfig
    from opsrl.errors import ConfigError

    shield = task_shield_from_file(robust_file, "stationkeep")
    js = jax_envs.JaxShield.from_shield(shield)
    rng = np.random.default_rng(4)
    n = 4000
    summ = {
        "control_error_km": rng.uniform(0, 150, n),
        "sigma_pos_km": rng.uniform(0, 20, n),
        "state_error_km": rng.uniform(0, 150, n),
        "decisions_since_fix": rng.integers(0, 6, n).astype(float),
        "fix_sigma_pos_km": rng.choice([SIGMA_POST, SIGMA_P0], n),
    }
    actions = rng.integers(0, 3, n)
    want_modes, want_hit = shield.filter(summ, actions)
    got_modes, got_hit = js.filter(summ, actions)
    np.testing.assert_array_equal(np.asarray(got_modes), want_modes)
    np.testing.assert_array_equal(np.asarray(got_hit), want_hit)
    assert 0 < want_hit.sum() < n

    cfg = TrainConfig(task="stationkeep", trainer="jax", shield=True,
                      shield_file=str(robust_file), timesteps=4 * 16 * 12, n_envs=4,
                      n_steps=16, n_minibatches=2, n_epochs=1,
                      task_params={"j2_scale": 100.0})  # fmt: skip
    jax_ppo.train(cfg, tmp_path / "run", progress=False)
    m = pd.read_csv(tmp_path / "run" / "metrics.csv")
    assert m["interventions"].sum() > 0
    assert m["disallowed_modes_run"].sum() == 0

    env, _ = jax_ppo.make_env(cfg.replace(shield_file=None, shield=False))
    blind = dataclasses.replace(env, summary=lambda s: {
        k: v for k, v in env.summary(s).items() if k != "fix_sigma_pos_km"})  # fmt: skip
    with pytest.raises(ConfigError, match=r"shield_file.*fix_sigma_pos_km.*trainer: sb3"):
        jax_ppo._file_shield(str(robust_file), "stationkeep", blind)
