"""The jitted JAX PPO trainer: its parts against independent references, and a CLI run.

References: numpy dynamics and ``astro.elements_to_rv`` (environment), torch's Adam and
``clip_grad_norm_`` (optimiser), stable-baselines3's RolloutBuffer (GAE), the numpy
``Shield.filter`` (shield), a float64 numpy forward pass (saved policy). No timings here.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

from opsrl import astro
from opsrl.agents import jax_envs, jax_ppo
from opsrl.cli import main
from opsrl.config import TrainConfig
from opsrl.tasks.stationkeep import functional as sk_functional
from opsrl.tasks.stationkeep.params import StationkeepParams
from opsrl.tasks.stationkeep.task import BatchState, StationkeepBackend
from opsrl.xp import jax_numpy

jnp = jax_numpy()
import jax  # noqa: E402  (after jax_numpy() enabled float64)


def test_elements_to_rv_equals_numpy():
    rng = np.random.default_rng(3)
    el = [rng.uniform(7000, 7200, 5), rng.uniform(0, 0.1, 5), *rng.uniform(0, 6.2, (4, 5))]
    want = astro.elements_to_rv(42828.314, *el)
    got = np.asarray(sk_functional.elements_to_rv(42828.314, *(jnp.asarray(x) for x in el)))
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-9)


def test_stationkeep_jax_env_equals_numpy_backend():
    """Same ICs, modes and noise: the jitted JAX step equals the numpy backend (5 steps)."""
    p = StationkeepParams()
    env = jax_envs.make_jax_env("stationkeep", p, "ldr")
    n = 12
    state, obs = jax.jit(env.sample, static_argnums=1)(jax.random.PRNGKey(0), n)
    ref = StationkeepBackend(p, n, array="numpy")
    np_state = BatchState(*(np.asarray(a) for a in state))  # with the fix clock
    np.testing.assert_allclose(np.asarray(obs), ref.observe(np_state, "ldr"), rtol=1e-6)
    step = jax.jit(env.step)
    rng = np.random.default_rng(1)
    for _ in range(5):
        modes = rng.integers(0, 3, n)
        noise = rng.standard_normal((n, 6))
        state, obs, reward, failure = step(state, jnp.asarray(modes), jnp.asarray(noise))
        np_state, out = ref.step(np_state, modes, noise, "ldr")
        for a, b in zip(state, np_state, strict=True):
            np.testing.assert_allclose(np.asarray(a), b, rtol=1e-10, atol=1e-9)
        want = ref.summary(np_state)
        for k, v in env.summary(state).items():  # the shield's labels, clock included
            np.testing.assert_allclose(np.asarray(v), want[k], rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(np.asarray(reward), out.reward, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(failure), out.failure)
        np.testing.assert_allclose(np.asarray(obs), out.obs, rtol=1e-5, atol=1e-6)


def test_stationkeep_jax_ics_follow_the_sampling_rule():
    """StationkeepParams.sample's distributions: truth a in [7050, 7150] km, e <= 0.02,
    i <= 60 deg, reference within 10 km in a, estimate error ~ N(0, P0) (10 km 1-sigma)."""
    p = StationkeepParams()
    env = jax_envs.make_jax_env("stationkeep", p, "ldr")
    s, _ = jax.jit(env.sample, static_argnums=1)(jax.random.PRNGKey(5), 4000)
    x, xr, xe = (np.asarray(a) for a in (s.x_true, s.x_ref, s.x_est))
    r, v = np.linalg.norm(x[:, :3], axis=1), np.linalg.norm(x[:, 3:], axis=1)
    a = 1.0 / (2.0 / r - v**2 / p.mu_km3_s2)
    assert (p.ic_sma_min_km, p.ic_sma_max_km, p.ic_inc_max_deg) == (7050, 7150, 60)
    assert p.ic_ref_sma_offset_max_km == 10
    assert a.min() >= p.ic_sma_min_km - 1e-6 and a.max() <= p.ic_sma_max_km + 1e-6
    h = np.cross(x[:, :3], x[:, 3:])
    inc = np.degrees(np.arccos(h[:, 2] / np.linalg.norm(h, axis=1)))
    assert inc.max() <= p.ic_inc_max_deg + 1e-9 and inc.min() >= 0
    rr, vr = np.linalg.norm(xr[:, :3], axis=1), np.linalg.norm(xr[:, 3:], axis=1)
    ar = 1.0 / (2.0 / rr - vr**2 / p.mu_km3_s2)
    assert np.abs(ar - a).max() <= p.ic_ref_sma_offset_max_km + 1e-6
    err = (xe - x)[:, :3]
    assert abs(err.std() - 10.0) < 0.3 and abs(err.mean()) < 0.5


def test_jax_shield_equals_numpy_shield():
    rng = np.random.default_rng(0)
    for task, ranges in (
        ("stationkeep", {"control_error_km": 120, "sigma_pos_km": 8}),
        ("leo", {"omega_BN_norm_rad_s": 0.1, "wheel_speed_max_rpm": 3200, "stored_charge_wh": 25}),
    ):
        sh = jax_ppo.default_shield(task, 1.0)
        js = jax_envs.JaxShield.from_shield(sh)
        summ = {k: rng.uniform(-0.1 * hi, hi, 5000) for k, hi in ranges.items()}
        for k in summ:  # values exactly on thresholds belong to the lower interval
            v = next(v for v in sh.abstraction.variables if v.key == k)
            summ[k][: len(v.thresholds)] = v.thresholds
        actions = rng.integers(0, 3, 5000)
        want_modes, want_hit = sh.filter(summ, actions)
        got_modes, got_hit = js.filter({k: jnp.asarray(v) for k, v in summ.items()}, actions)
        np.testing.assert_array_equal(np.asarray(got_modes), want_modes)
        np.testing.assert_array_equal(np.asarray(got_hit), want_hit)
        assert 0 < want_hit.sum() < 5000


def test_adam_with_clipping_equals_torch():
    rng = np.random.default_rng(2)
    shapes = {"a": (3, 4), "b": (4,)}
    p0 = {k: rng.standard_normal(s).astype(np.float32) for k, s in shapes.items()}
    grads = [{k: 3 * rng.standard_normal(s).astype(np.float32) for k, s in shapes.items()}]
    grads += [{k: 0.01 * g for k, g in grads[0].items()}]  # second step: below the clip
    tp = {k: torch.tensor(v, requires_grad=True) for k, v in p0.items()}
    opt = torch.optim.Adam(list(tp.values()), lr=2.5e-4, eps=1e-5)
    jp = {k: jnp.asarray(v) for k, v in p0.items()}
    st = jax_ppo.adam_init(jp)
    upd = jax.jit(jax_ppo.adam_update, static_argnums=(3, 4))
    for g in grads * 2:
        opt.zero_grad()
        for k in tp:
            tp[k].grad = torch.tensor(g[k])
        torch.nn.utils.clip_grad_norm_(list(tp.values()), 0.5)
        opt.step()
        jp, st, _ = upd({k: jnp.asarray(v) for k, v in g.items()}, st, jp, 2.5e-4, 0.5)
        for k in tp:  # float32: the same arithmetic up to an ulp or two
            np.testing.assert_allclose(np.asarray(jp[k]), tp[k].detach().numpy(), rtol=1e-6)


def test_gae_equals_sb3_rollout_buffer():
    t, n, gamma, lam = 7, 3, 0.99, 0.95
    rng = np.random.default_rng(4)
    values = rng.standard_normal((t, n)).astype(np.float32)
    rewards = rng.standard_normal((t, n)).astype(np.float32)
    dones = rng.random((t, n)) < 0.3
    last_v = rng.standard_normal(n).astype(np.float32)
    buf = RolloutBuffer(t, spaces.Box(-1, 1, (1,)), spaces.Discrete(3), "cpu", lam, gamma, n)
    starts = np.vstack([np.zeros((1, n), bool), dones[:-1]])
    for k in range(t):
        buf.add(
            np.zeros((n, 1)), np.zeros((n, 1)), rewards[k], starts[k],
            torch.tensor(values[k]), torch.zeros(n),
        )  # fmt: skip
    buf.compute_returns_and_advantage(torch.tensor(last_v), dones[-1])
    got = jax_ppo.gae(*(jnp.asarray(x) for x in (values, rewards, dones, last_v)), gamma, lam)
    np.testing.assert_allclose(np.asarray(got), buf.advantages, rtol=1e-5, atol=1e-6)


def _sb3_params(model):
    """An SB3 MlpPolicy's weights as the jax trainer's parameter dict (weights transposed)."""
    sd = {k: v.detach().numpy() for k, v in model.policy.state_dict().items()}
    p = {}
    for net, src in (("pi", "mlp_extractor.policy_net"), ("vf", "mlp_extractor.value_net")):
        for k in range(2):  # Linear, Tanh, Linear, Tanh: the Linears are modules 0 and 2
            p[f"{net}/{k}/w"] = sd[f"{src}.{2 * k}.weight"].T
            p[f"{net}/{k}/b"] = sd[f"{src}.{2 * k}.bias"]
    for net, head in (("pi", "action_net"), ("vf", "value_net")):
        p[f"{net}/out/w"], p[f"{net}/out/b"] = sd[f"{head}.weight"].T, sd[f"{head}.bias"]
    return {k: np.array(v, np.float32) for k, v in p.items()}


@pytest.mark.parametrize("impl", ["rbg", "threefry2x32"])
def test_permutation_is_jax_random_permutation(impl):
    # 1536: the default rollout (one sort round); 2000: two rounds (n > 1625)
    f = jax.jit(jax_ppo.permutation, static_argnums=1)
    for n in (1, 5, 1536, 2000):
        for seed in range(3):
            key = jax.random.key(seed, impl=impl)
            want = np.asarray(jax.random.permutation(key, n))
            got = np.asarray(f(key, n))
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(np.sort(got), np.arange(n))


def test_ppo_update_equals_sb3_train(monkeypatch):
    """Three PPO updates (advantage normalisation per minibatch, clipped surrogate, value and
    entropy terms, gradient clipping, Adam state carried over) from SB3's own rollouts, with
    SB3's minibatch permutations: the jax trainer's loss and optimiser give SB3's parameters.
    The LEO episodes are cut to 10 decisions so the rollouts hold truncations (bootstrapped)."""
    from functools import partial

    from opsrl.agents import ppo

    torch.manual_seed(0)
    cfg = TrainConfig(
        task="leo", seed=0, n_envs=4, n_steps=32, n_minibatches=4, n_epochs=2,
        timesteps=128, checkpoint_every=0, task_params={"n_decisions": 10},
    )  # fmt: skip
    venv = ppo.make_vec_env(cfg)
    venv.seed(0)
    model = ppo.build_model(cfg, venv, 0)
    _, callback = model._setup_learn(cfg.timesteps, None)
    grad_fn = jax.jit(jax.value_and_grad(partial(jax_ppo._ppo_loss, cfg), has_aux=True))
    adam = jax.jit(jax_ppo.adam_update, static_argnums=(3, 4))
    params = {k: jnp.asarray(v) for k, v in _sb3_params(model).items()}
    opt = jax_ppo.adam_init(params)
    perms: list[np.ndarray] = []
    permutation = np.random.permutation

    def recorded(n):  # SB3's RolloutBuffer.get draws one permutation per epoch
        perms.append(permutation(n))
        return perms[-1]

    monkeypatch.setattr(np.random, "permutation", recorded)
    for _ in range(3):
        model.collect_rollouts(venv, callback, model.rollout_buffer, cfg.n_steps)
        perms.clear()
        model.train()  # flattens the buffer in place: the arrays the minibatches index
        buf = model.rollout_buffer
        flat = [buf.observations, buf.actions[:, 0].astype(np.int64)]
        flat += [buf.log_probs[:, 0], buf.advantages[:, 0], buf.returns[:, 0]]
        assert len(perms) == cfg.n_epochs
        for perm in perms:
            for idx in perm.reshape(cfg.n_minibatches, cfg.batch_size):
                (_, _), g = grad_fn(params, tuple(jnp.asarray(x[idx]) for x in flat))
                params, opt, _ = adam(g, opt, params, cfg.learning_rate, cfg.max_grad_norm)
        want = _sb3_params(model)
        for k, v in want.items():  # float32 arithmetic in another order: a few ulps
            np.testing.assert_allclose(np.asarray(params[k]), v, rtol=0, atol=2e-6, err_msg=k)
    assert int(opt.count) == 3 * cfg.n_epochs * cfg.n_minibatches


def test_init_is_orthogonal_with_sb3_gains():
    p = jax_ppo.init_params(jax.random.PRNGKey(0), 4, 3, (64, 64))
    assert sorted(p) == sorted(
        f"{net}/{k}/{w}" for net in ("pi", "vf") for k in ("0", "1", "out") for w in "wb"
    )
    for name, gain in (("pi/0/w", math.sqrt(2)), ("vf/1/w", math.sqrt(2)), ("pi/out/w", 0.01)):
        sv = np.linalg.svd(np.asarray(p[name]), compute_uv=False)
        np.testing.assert_allclose(sv, gain, rtol=1e-5)
    assert p["vf/out/w"].shape == (64, 1) and not np.any(np.asarray(p["pi/0/b"]))


TASK_PARAMS = "task_params: {integrator_dt_s: 300.0}"
SMALL = {"n_envs": 8, "n_steps": 16, "n_minibatches": 2, "n_epochs": 2, "timesteps": 384}


@pytest.fixture(scope="module")
def shielded_run(tmp_path_factory):
    """``opsrl train --trainer jax --seeds 0-1 --shield`` on stationkeeping (3 updates)."""
    out = tmp_path_factory.mktemp("jaxrun") / "run"
    cfg = tmp_path_factory.mktemp("cfg") / "small.yaml"
    # one RK4 step per decision keeps the compiled program (and the test) small
    cfg.write_text("\n".join([*(f"{k}: {v}" for k, v in SMALL.items()), TASK_PARAMS]))
    argv = ["train", "--trainer", "jax", "--seeds", "0-1", "--shield", "--no-progress"]
    assert main([*argv, "--config", str(cfg), "--out", str(out)]) == 0
    return out


def test_run_directory_holds_per_seed_arrays_and_results(shielded_run):
    res = json.loads((shielded_run / "results.json").read_text())
    assert res["trainer"] == "jax" and res["num_timesteps"] == 384
    assert [m["seed"] for m in res["members"]] == [0, 1]
    assert json.loads((shielded_run / "status.json").read_text())["status"] == "done"
    import pandas as pd
    from safetensors.numpy import load_file

    weights = []
    for s in (0, 1):
        d = shielded_run / f"seed_{s}"
        assert json.loads((d / "results.json").read_text())["members"][0]["seed"] == s
        assert "trainer: jax" in (d / "config.yaml").read_text()
        m = pd.read_csv(d / "metrics.csv")
        assert list(m["num_timesteps"]) == [128, 256, 384]
        # the shield ran inside the scan: it replaced modes, and never let a disallowed one
        # run in a state where it allows some (the fail state allows none, as in Shield)
        assert m["interventions"].sum() > 0 and m["disallowed_modes_run"].sum() == 0
        assert (d / "policy.safetensors").read_bytes()[:8] != b"\x80\x04"  # not a pickle
        weights.append(load_file(str(d / "policy.safetensors"))["pi/0/w"])
    assert not np.array_equal(*weights)  # seeds are distinct programs' lanes
    assert main(["evaluate", "--run", str(shielded_run), "--episodes", "2"]) == 2  # 2 seeds


def test_saved_policy_acts_as_the_jitted_policy(shielded_run, tmp_path):
    cfg, policy = jax_ppo.load_run(shielded_run / "seed_1")
    assert cfg.trainer == "jax" and cfg.seed == 1 and cfg.shield
    obs = np.random.default_rng(0).uniform(-3, 3, (10_000, 4)).astype(np.float32)
    params = jax_ppo.load_policy_params(shielded_run / "seed_1" / "policy.safetensors")
    jitted = jax.jit(lambda p, o: jnp.argmax(jax_ppo.policy_logits(p, o), axis=-1))
    want = np.asarray(jitted({k: jnp.asarray(v) for k, v in params.items()}, jnp.asarray(obs)))
    got = policy.act(obs, np.zeros(10_000, np.int64))
    np.testing.assert_array_equal(got, want)
    # an independent float64 numpy forward pass agrees wherever the top two logits differ
    logits = jax_ppo.policy_logits({k: v.astype(np.float64) for k, v in params.items()}, obs, np)
    top2 = np.sort(logits, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-5
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(got[clear], np.argmax(logits, axis=1)[clear])
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--run", str(shielded_run / "seed_1"), "--episodes", "3"]
    assert main([*argv, "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert len(r["returns"]) == 3 and r["policy"] == "shielded ppo-jax"


def test_bad_trainer_and_seeds_are_config_errors(tmp_path):
    with pytest.raises(Exception, match="trainer"):
        TrainConfig(trainer="torch")
    # (sb3 trains --seeds one after another since the trainer interface: a range naming no seed)
    assert main(["train", "--seeds", "2-0", "--out", str(tmp_path / "x")]) == 2
    assert main(["train", "--trainer", "jax", "--seeds", "a-b", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_leo_kernel_callback_env_equals_the_numba_backend():
    """The LEO surrogate kernel as the jitted env calls it (an XLA custom call; also under
    vmap, as for several seeds) gives the numba backend's states, rewards, failures and
    observations (tests/agents/test_leo_ffi.py: either call path, bit for bit)."""
    from opsrl.tasks.leo import surrogate
    from opsrl.tasks.leo.params import LEOParams
    from opsrl.tasks.leo.task import SurrogateBackend

    p = LEOParams()
    env = jax_envs.make_jax_env("leo", p, "ldr", "numba", ic_pool=64)
    state, obs = env.sample(jax.random.PRNGKey(0), 6)
    ref = SurrogateBackend(p, 6, array="numba")
    np_state = surrogate.SurrogateState(*(np.asarray(a) for a in state))
    np.testing.assert_allclose(np.asarray(obs), ref.observe(np_state, "ldr"), rtol=1e-6)
    step = jax.jit(env.step)
    vstep = jax.jit(jax.vmap(env.step))
    for modes in ([0, 1, 2, 0, 1, 2], [2, 2, 0, 0, 1, 1]):
        m = np.array(modes)
        twice = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), state)
        v_out = vstep(twice, jnp.stack([jnp.asarray(m)] * 2), jnp.zeros((2, 6, 0)))
        state, obs, reward, failure = step(state, jnp.asarray(m), jnp.zeros((6, 0)))
        np_state, out = ref.step(np_state, m, np.zeros((6, 0)), "ldr")
        for a, b in zip(state, np_state, strict=True):
            np.testing.assert_allclose(np.asarray(a), b, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(reward), out.reward, rtol=1e-12)
        np.testing.assert_array_equal(np.asarray(failure), out.failure)
        np.testing.assert_allclose(np.asarray(obs), out.obs, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(np.asarray(v_out[2][1]), out.reward, rtol=1e-12)


def _weights(d):
    from safetensors.numpy import load_file

    return load_file(str(d / "policy.safetensors"))


def test_a_seed_of_a_multi_seed_program_is_the_seed_trained_alone(shielded_run, tmp_path):
    """Each member draws its own random stream (jax_ppo.per_member): seed 1 of the 2-seed
    shielded program is bit for bit the same run as seed 1 trained by itself."""
    cfg, _ = jax_ppo.load_run(shielded_run / "seed_1")
    jax_ppo.train(cfg, tmp_path / "alone", progress=False)
    want, got = _weights(shielded_run / "seed_1"), _weights(tmp_path / "alone")
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])


def test_grid_members_equal_their_config_trained_alone(tmp_path):
    """``--seeds 0-1 --grid learning_rate=.. --grid ent_coef=..``: 8 members in one program,
    the hyperparameters traced per member; a member equals its config trained alone (the
    config's constants folded in: float32 rounding apart), and the settings take effect."""
    cfg_file = tmp_path / "small.yaml"
    cfg_file.write_text("\n".join([*(f"{k}: {v}" for k, v in SMALL.items()), TASK_PARAMS]))
    out = tmp_path / "grid"
    argv = ["train", "--trainer", "jax", "--seeds", "0-1", "--config", str(cfg_file)]
    argv += ["--grid", "learning_rate=2.5e-4,1e-3", "--grid", "ent_coef=0.1,0.3"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert len(res["members"]) == 8
    assert sorted({m["seed"] for m in res["members"]}) == [0, 1]
    assert res["grid"] == {"ent_coef": [0.1, 0.3], "learning_rate": [2.5e-4, 1e-3]}
    members = {
        (m["settings"]["learning_rate"], m["settings"]["ent_coef"], m["seed"]): out / m["dir"]
        for m in res["members"]
    }
    assert len(members) == 8  # settings outer, seeds inner: member_5 = (1e-3, 0.1, seed 1)
    assert members[(1e-3, 0.1, 1)] == out / "member_5"
    d = members[(1e-3, 0.3, 1)]
    cfg, _ = jax_ppo.load_run(d)
    assert (cfg.learning_rate, cfg.ent_coef, cfg.seed) == (1e-3, 0.3, 1)
    jax_ppo.train(cfg, tmp_path / "alone", progress=False)
    alone, member = _weights(tmp_path / "alone"), _weights(d)
    for k in alone:
        np.testing.assert_allclose(member[k], alone[k], rtol=0, atol=2e-5)
    import pandas as pd

    ma, mm = pd.read_csv(tmp_path / "alone" / "metrics.csv"), pd.read_csv(d / "metrics.csv")
    np.testing.assert_allclose(mm["value_loss"], ma["value_loss"], rtol=1e-4)
    np.testing.assert_allclose(mm["ep_return_mean"], ma["ep_return_mean"], rtol=1e-5)

    def gap(a, b):
        wa, wb = _weights(members[a]), _weights(members[b])
        return max(float(np.abs(wa[k] - wb[k]).max()) for k in wa)

    # same seed (same initial network, same first episodes): the setting moves the weights
    # far beyond the rounding above; 4x the learning rate moves them most
    assert gap((1e-3, 0.3, 1), (2.5e-4, 0.3, 1)) > 1e-3
    assert gap((1e-3, 0.3, 1), (1e-3, 0.1, 1)) > 1e-4
    assert gap((1e-3, 0.3, 0), (1e-3, 0.3, 1)) > 1e-2  # another seed: another network
    with pytest.raises(Exception, match="member_<k>"):
        jax_ppo.load_run(out)


def test_grid_refuses_what_changes_shapes(tmp_path):
    base = TrainConfig(trainer="jax", **SMALL)
    with pytest.raises(jax_ppo.ConfigError) as e:
        jax_ppo.check_members([base, base.replace(n_steps=32)])
    assert e.value.field == "n_steps" and "shapes" in e.value.why
    with pytest.raises(jax_ppo.ConfigError) as e:
        jax_ppo.check_members([base, base.replace(obs_model="full")])
    assert e.value.field == "obs_model"
    with pytest.raises(jax_ppo.ConfigError, match="same seed and settings"):
        jax_ppo.check_members([base, base.replace(torch_threads=2)])
    jax_ppo.check_members([base, base.replace(gamma=0.9), base.replace(seed=4)])  # fine
    with pytest.raises(jax_ppo.ConfigError) as e:
        jax_ppo.expand_grid(base, [0], {"n_steps": [32, 64]})
    assert e.value.field == "grid" and e.value.value == "n_steps" and "shapes" in e.value.why
    with pytest.raises(jax_ppo.ConfigError, match="gamma"):
        jax_ppo.expand_grid(base, [0], {"gamma": [0.9, 1.5]})  # TrainConfig's own range check
    members = jax_ppo.expand_grid(base, [3, 1], {"gamma": [0.9, 0.99], "clip_range": [0.2]})
    assert [(c.gamma, c.clip_range, c.seed) for c in members] == [
        (0.9, 0.2, 3), (0.9, 0.2, 1), (0.99, 0.2, 3), (0.99, 0.2, 1)
    ]  # fmt: skip
    for bad in (["--grid", "n_steps=32,64"], ["--grid", "gamma"], ["--grid", "gamma=a,b"]):
        argv = ["train", "--trainer", "jax", *bad, "--out", str(tmp_path / "x")]
        assert main(argv) == 2
    assert main(["train", "--grid", "gamma=0.9,0.99", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
