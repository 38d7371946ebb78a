"""The LEO task through the environment layer: both backends, both observation models."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import opsrl  # noqa: F401
from opsrl.envs.env import OpsEnv
from opsrl.envs.vector import OpsVectorEnv
from opsrl.tasks.base import ConfigError

pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space.*")


@pytest.mark.parametrize("obs_model,dim", [("full", 13), ("ldr", 5)])
def test_surrogate_check_env(obs_model, dim):
    env = gymnasium.make("opsrl/LEOHealth-v0", obs_model=obs_model)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (dim,)


def test_demo_ic_observation_is_eq19():
    env = OpsEnv("leo", ic="demo")
    obs, info = env.reset(seed=0)
    # |sigma_BR| (static attitude vs nadir), |omega|/0.05, max wheel / 3000 rpm,
    # charge / 20 Wh, eclipse flag
    assert obs[1] == 0.0
    assert obs[2] == pytest.approx(400 / 3000)
    assert obs[3] == pytest.approx(15 / 20)
    assert info["stored_charge_wh"] == 15.0


def test_surrogate_batched_equals_single():
    n, seed = 3, 5
    acts = np.random.default_rng(2).integers(3, size=(20, n))
    venv = gymnasium.make_vec(
        "opsrl/LEOHealth-v0", num_envs=n, vectorization_mode="vector_entry_point"
    )
    assert isinstance(venv, OpsVectorEnv)
    obs, _ = venv.reset(seed=seed)
    batched = [obs]
    for a in acts:
        batched.append(venv.step(a)[0])
    for i in range(n):
        env = OpsEnv("leo")
        o, _ = env.reset(seed=seed + i)
        single = [o] + [env.step(int(a))[0] for a in acts[:, i]]
        np.testing.assert_allclose(np.stack(single), np.stack(batched)[:, i], rtol=1e-5, atol=1e-6)


def test_surrogate_step_summary_info_matches_state():
    """The step's summary entries (computed once and cached with the state, issue 10) are the
    norms and maxima of the state's own vectors, and the cached dict is the caller's copy."""
    from opsrl.tasks.leo import surrogate as sur

    venv = gymnasium.make_vec(
        "opsrl/LEOHealth-v0", num_envs=4, vectorization_mode="vector_entry_point"
    )
    venv.reset(seed=3)
    _, _, _, _, info = venv.step(np.array([0, 1, 2, 1]))
    core = venv.unwrapped.core
    s = sur.summary(core.state)
    for key, vec in (("sigma_BR_nadir_norm", "sigma_BR_nadir"),
                     ("omega_BN_norm_rad_s", "omega_BN_rad_s")):  # fmt: skip
        np.testing.assert_allclose(info[key], np.linalg.norm(s[vec], axis=-1), rtol=1e-15)
        assert np.all(info[key] > 0)
    np.testing.assert_array_equal(
        info["wheel_speed_max_rpm"], np.abs(s["wheel_speed_rpm"]).max(axis=-1)
    )
    got = core.backend.summary(core.state)
    got["extra"] = np.zeros(4)
    assert "extra" not in core.backend.summary(core.state)


def test_basilisk_id_refuses_batches():
    with pytest.raises(ConfigError, match="one simulation per process"):
        OpsVectorEnv("leo", num_envs=2, backend="basilisk")


@pytest.mark.basilisk
def test_basilisk_check_env_and_episode_end():
    env = gymnasium.make("opsrl/LEOHealthBasilisk-v0", obs_model="full")
    check_env(env.unwrapped, skip_render_check=True)
    env = OpsEnv("leo", backend="basilisk", ic="demo")
    env.reset(seed=0)
    total = 0.0
    for _ in range(540):  # always science drains the battery
        _, r, term, trunc, info = env.step(0)
        total += r
        if term or trunc:
            break
    assert term and info["failure_reason"] == "battery_empty"
    assert -1.0 < total < 0.0
