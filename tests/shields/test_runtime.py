"""Abstraction, task safety models, the runtime shield, the heuristic and shielded PPO."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import opsrl  # noqa: F401
from opsrl.agents.heuristic import heuristic_policy
from opsrl.envs.core import BatchCore
from opsrl.envs.shielding import ShieldWrapper, default_shield
from opsrl.shields.abstraction import Abstraction, Variable
from opsrl.tasks.leo import shield as leo_shield
from opsrl.tasks.stationkeep import shield as sk_shield


def test_abstraction_table1_levels_and_lumped_fail():
    ab = leo_shield.ABSTRACTION
    assert ab.n_states == 9  # q0..q7 + fail (paper Eq. 8)
    summary = {
        "omega_BN_norm_rad_s": np.array([0.01, 0.06, 0.01, 0.01, 0.01, 0.01]),
        "wheel_speed_max_rpm": np.array([500.0, 500.0, 1200.0, 1600.0, 500.0, 1000.0]),
        "stored_charge_wh": np.array([10.0, 10.0, 10.0, 10.0, 3.0, 0.0]),
    }
    q = ab.classify(summary)
    names = [ab.state_names[i] for i in q]
    assert names[0] == "rate=nominal&wheel=nominal&charge=nominal"
    assert names[1] == "rate=high&wheel=nominal&charge=nominal"
    assert names[2] == "rate=nominal&wheel=alert&charge=nominal"
    assert names[3] == "fail"  # over the 1500 rpm safety limit
    assert names[4] == "rate=nominal&wheel=nominal&charge=low"
    assert names[5] == "fail"  # empty battery; 1000 rpm exactly is still nominal


def test_variable_validation():
    with pytest.raises(ValueError, match="labels"):
        Variable("x", "x", (1.0,), ("a",))
    with pytest.raises(ValueError, match="ascend"):
        Variable("x", "x", (2.0, 1.0), ("a", "b", "c"))
    with pytest.raises(KeyError, match="lacks"):
        Abstraction((Variable("x", "x", (1.0,), ("a", "b")),)).classify({"y": np.zeros(1)})


def test_stationkeep_shield_follows_fig7_rules():
    sh = default_shield("stationkeep")
    ab = sk_shield.ABSTRACTION
    modes = list(sh.mode_names)

    def allowed(**labels):
        return {modes[a] for a in np.flatnonzero(sh.allowed[ab.state_index(**labels)])}

    # near the limit, low covariance: the burn is forced
    assert allowed(ctrl="high", cov="low") == {"orbit_control"}
    # both high: estimate first
    assert allowed(ctrl="high", cov="high") == {"orbit_determination"}
    assert allowed(ctrl="nominal", cov="low") == set(modes)
    assert sh.value[: ab.fail_state].min() == 1.0  # the expert model's winning region


def test_leo_shield_forbids_desat_while_tumbling_near_wheel_limit():
    sh = default_shield("leo")
    ab = leo_shield.ABSTRACTION
    s = ab.state_index(rate="high", wheel="alert", charge="nominal")
    assert sh.value[s] < 1.0  # the tumble hazard leaves no sure way out
    s = ab.state_index(rate="high", wheel="nominal", charge="nominal")
    assert [sh.mode_names[a] for a in np.flatnonzero(sh.allowed[s])] == ["charge"]
    s = ab.state_index(rate="nominal", wheel="alert", charge="nominal")
    assert [sh.mode_names[a] for a in np.flatnonzero(sh.allowed[s])] == ["desaturation"]


def test_runtime_shield_replaces_disallowed_modes():
    core = BatchCore("stationkeep", 3, ic="demo", shield=default_shield("stationkeep"))
    core.seed([0, 1, 2])
    core.reset()
    # demo IC: control error ~71 km (high) with a 17 km sigma (high) -> estimation forced
    out = core.step(np.array([0, 1, 2]))
    np.testing.assert_array_equal(out.info["mode"], [1, 1, 1])
    np.testing.assert_array_equal(out.info["shield_intervened"], [True, False, True])
    assert core.ep_interventions.tolist() == [1, 0, 1]


def test_make_with_shield_and_wrapper():
    env = gymnasium.make("opsrl/Stationkeep-v0", ic="demo", shield=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert info["shield_intervened"] and info["mode"] == 1 and info["episode_interventions"] == 1
    venv = gymnasium.make_vec(
        "opsrl/Stationkeep-v0",
        num_envs=2,
        ic="demo",
        vectorization_mode="vector_entry_point",
        shield=True,
    )
    venv.reset(seed=0)
    _, _, _, _, info = venv.step(np.array([0, 2]))
    assert info["shield_intervened"].all()
    plain = gymnasium.make("opsrl/Stationkeep-v0", ic="demo")
    wrapped = ShieldWrapper(plain)
    wrapped.reset(seed=0)
    _, _, _, _, info = wrapped.step(2)
    assert info["shield_intervened"] and wrapped.interventions == 1


def test_heuristic_is_algorithm_2():
    h = heuristic_policy("stationkeep", "ldr")
    p = sk_shield.StationkeepParams()
    # obs ldr = [|e_c|/L, |e_c,v|/(nL), |sigma_r|/L, |sigma_v|/(nL)], L = 10 km
    obs = np.array(
        [[0.5, 0, 0.1, 0], [5.0, 0, 0.1, 0], [5.0, 0, 1.0, 0], [0.5, 0, 1.0, 0]], dtype=np.float32
    )
    assert p.obs_length_km == 10.0
    # nominal -> science (reward mode); otherwise the shield strategy
    assert h.act(obs, np.zeros(4, dtype=int)).tolist() == [0, 2, 1, 1]
    lh = heuristic_policy("leo", "ldr")
    # ldr = [|sigma_BR|, |omega|/0.05, max wheel/3000, charge/20, eclipse]
    lobs = np.array(
        [[0.1, 0.1, 0.2, 0.8, 0], [0.1, 0.1, 0.2, 0.1, 0], [0.1, 0.1, 0.4, 0.8, 1]],
        dtype=np.float32,
    )
    assert lh.act(lobs, np.zeros(3, dtype=int)).tolist() == [0, 1, 2]


def test_shielded_ppo_with_masking_trains(tmp_path, monkeypatch):
    """MaskablePPO samples only allowed modes: every mode it chose during training was
    allowed by the shield's mask in that state (while the masks did forbid modes in some
    states). The one exception is the lumped ``fail`` state of the abstraction, which has no
    allowed mode at all (it is absorbing in the safety game) and which a spacecraft can
    occupy for a few decisions before the backend terminates its episode.
    """
    from opsrl.agents import ppo
    from opsrl.config import TrainConfig

    chosen, masks, states = [], [], []
    real_make = ppo.make_vec_env

    def recording_make(cfg):
        venv = real_make(cfg)
        core = venv.core
        real_step = core.step

        def step(actions):
            masks.append(core.action_masks().copy())
            chosen.append(np.asarray(actions).reshape(-1).copy())
            states.append(core.shield.classify(core.summary()))
            return real_step(actions)

        core.step = step
        return venv

    monkeypatch.setattr(ppo, "make_vec_env", recording_make)
    cfg = TrainConfig(
        timesteps=1024,
        n_envs=8,
        shield=True,
        action_masking=True,
        intervention_penalty=0.01,
        checkpoint_every=0,
    )
    res = ppo.train(cfg, tmp_path / "run", progress=False)
    assert res["status"] == "done"
    m, a, q = np.stack(masks), np.stack(chosen), np.stack(states)
    assert m.shape == (1024 // 8, 8, 3) and a.shape == q.shape == (1024 // 8, 8)
    fail = q == sk_shield.ABSTRACTION.fail_state
    np.testing.assert_array_equal(~m.any(axis=2), fail)  # no allowed mode only in fail
    ok = np.take_along_axis(m, a[..., None], axis=2)[..., 0]
    assert np.all(ok | fail), f"disallowed modes chosen at (step, env) {np.argwhere(~ok & ~fail)}"
    assert np.sum(~m.all(axis=2) & ~fail) >= 10  # masks forbade modes (measured: 24 of 1024)
    _, model = ppo.load_run(tmp_path / "run")
    assert type(model).__name__ == "MaskablePPO"


def test_spec_shield_equals_plain_for_g_not_fail_and_enforces_implication():
    from opsrl.shields.synthesis import synthesize, synthesize_spec

    model = leo_shield.safety_model()
    plain, _, _ = synthesize(model)
    same, _ = synthesize_spec(model, "G !fail")
    np.testing.assert_array_equal(same.allowed, plain.allowed)
    np.testing.assert_allclose(same.value, plain.value)

    spec, _ = synthesize_spec(model, "G !fail & G (charge_low -> X !wheel_alert)")
    ab = model.abstraction
    low_alert = [ab.state_index(rate=r, wheel="alert", charge="low") for r in ("nominal", "high")]
    assert spec.value[low_alert].max() < 1.0  # a state that already breaks nothing, but risky
    # start near both thresholds (3-5 Wh, wheels up to 999 rpm): behind the spec shield random
    # modes never go from a winning low-charge state to wheels on alert; behind the plain
    # G !fail shield they do
    win = spec.value >= 1.0

    def run(shield):
        core = BatchCore(
            "leo",
            200,
            shield=shield,
            autoreset=False,
            charge_init_min_wh=3.0,
            charge_init_max_wh=5.0,
            wheel_init_speed_max_rpm=999.0,
        )
        core.seed(list(range(200)))
        core.reset()
        rng = np.random.default_rng(0)
        s = ab.classify(core.summary())
        cases = violations = 0
        for _ in range(60):
            out = core.step(rng.integers(3, size=200))
            s_next = ab.classify(out.info)
            low = np.array(["charge=low" in ab.state_names[i] for i in s])
            alert = np.array(["wheel=alert" in ab.state_names[i] for i in s_next])
            cases += int(np.sum(win[s] & low))
            violations += int(np.sum(win[s] & low & alert))
            s = s_next
        return cases, violations

    cases, violations = run(spec)
    assert cases > 500 and violations == 0
    cases, violations = run(plain)
    assert cases > 500 and violations > 0


def test_shield_vecenv_wrapper_installs_the_shield():
    from opsrl.envs.shielding import ShieldVecEnv
    from opsrl.envs.vector import OpsSB3VecEnv

    venv = ShieldVecEnv(OpsSB3VecEnv(BatchCore("stationkeep", 2, ic="demo")))
    venv.seed(0)
    venv.reset()
    venv.step(np.array([0, 2]))  # demo IC: both errors high -> estimation is forced
    assert venv.venv.core.ep_interventions.tolist() == [1, 1]


def test_shield_true_is_resolved_by_the_entry_points_not_by_batch_core():
    with pytest.raises(TypeError, match="resolved by OpsEnv / OpsVectorEnv"):
        BatchCore("stationkeep", 2, shield=True)
    assert BatchCore("stationkeep", 2, shield=None).shield is None
    env = gymnasium.make("opsrl/Stationkeep-v0", shield=True)
    assert env.unwrapped.core.shield is default_shield("stationkeep")
    own = default_shield("stationkeep", 0.5)
    venv = gymnasium.make_vec(
        "opsrl/Stationkeep-v0", num_envs=2, vectorization_mode="vector_entry_point", shield=own
    )
    assert venv.unwrapped.core.shield is own
