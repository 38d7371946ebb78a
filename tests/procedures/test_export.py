"""``opsrl export``: the onboard policy (paper Fig. 4) acts exactly as the trained one."""

from __future__ import annotations

import numpy as np
import pytest

from opsrl.agents import ppo
from opsrl.cli import main
from opsrl.config import TrainConfig
from opsrl.procedures import onboard
from opsrl.tasks.base import get_task

SMALL = {"task": "leo", "timesteps": 512, "n_envs": 4, "n_steps": 64, "checkpoint_every": 0}


@pytest.fixture(scope="module")
def shielded_run(tmp_path_factory):
    """A tiny shielded PPO run on the LEO surrogate (ldr observations)."""
    out = tmp_path_factory.mktemp("export") / "run"
    ppo.train(TrainConfig(**SMALL, shield=True), out, progress=False)
    return out


def _observations(n=10_000, seed=0):
    # ldr: |sigma_BR|, |omega| / 0.05, max wheel / 3000, charge / 20, eclipse; spread across
    # every threshold (rate 0.05 rad/s, wheels 1000/1500 rpm, charge 0/5 W h)
    rng = np.random.default_rng(seed)
    lo = np.array([0.0, 0.0, 0.0, -0.05, 0.0])
    hi = np.array([1.0, 2.0, 0.7, 1.0, 1.0])
    obs = rng.uniform(lo, hi, (n, 5)).astype(np.float32)
    obs[:, 4] = np.round(obs[:, 4])
    return obs


def test_npz_and_onnx_act_as_the_trained_policy(shielded_run, tmp_path, capsys):
    npz, onx = tmp_path / "policy.npz", tmp_path / "policy.onnx"
    argv = ["export", "--run", str(shielded_run), "--out", str(npz), "--onnx", str(onx)]
    assert main(argv) == 0
    assert "with its shield" in capsys.readouterr().out
    assert main(argv) == 2  # never overwrites
    cfg, model = ppo.load_run(shielded_run)
    obs = _observations()
    expected, _ = model.predict(obs, deterministic=True)
    p = onboard.load(str(npz))
    got = np.array([onboard.network_mode(p, o) for o in obs])
    np.testing.assert_array_equal(got, expected)
    # behind the shield: the shield classifies what the observation tells (Task.obs_summary)
    from opsrl.envs.shielding import default_shield

    task = get_task("leo")
    summary = task.obs_summary(obs, "ldr", task.params_type.nominal())
    shielded, overridden = default_shield("leo", cfg.shield_lambda).filter(summary, expected)
    assert overridden.sum() > 100  # the sample exercises the shield
    got = np.array([onboard.act(p, o) for o in obs])
    np.testing.assert_array_equal(got, shielded)

    import onnxruntime as ort

    sess = ort.InferenceSession(str(onx), providers=["CPUExecutionProvider"])
    logits, mode = sess.run(None, {"obs": obs})
    np.testing.assert_array_equal(mode, expected)


def test_a_jax_run_exports_the_same_actions(tmp_path):
    """The second trainer's policy plugs into the same onboard format (issue 12)."""
    from opsrl.agents import jax_policy, jax_ppo

    run = tmp_path / "jax"
    cfg = TrainConfig(**SMALL, trainer="jax")
    jax_ppo.train(cfg, run, progress=False)
    npz = tmp_path / "policy.npz"
    assert main(["export", "--run", str(run), "--out", str(npz)]) == 0
    _, pol = jax_policy.load_run(run)
    obs = _observations(seed=1)
    p = onboard.load(str(npz))
    got = np.array([onboard.network_mode(p, o) for o in obs])
    np.testing.assert_array_equal(got, pol.act(obs, np.zeros(len(obs), np.int64)))


def test_npz_holds_plain_arrays_only(shielded_run, tmp_path):
    npz = tmp_path / "policy.npz"
    assert main(["export", "--run", str(shielded_run), "--out", str(npz)]) == 0
    with np.load(npz, allow_pickle=False) as z:  # raises on any object array
        arrays = {k: z[k] for k in z.files}
    assert all(a.dtype != object for a in arrays.values())
    assert str(arrays["activation"]) == "tanh" and int(arrays["n_layers"]) == 3
    assert arrays["W0"].shape == (64, 5) and arrays["W2"].shape == (3, 64)


def test_onboard_module_imports_only_numpy():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(onboard))
    names = {
        a.name.split(".")[0]
        for n in ast.walk(tree)
        if isinstance(n, ast.Import | ast.ImportFrom)
        for a in (n.names if isinstance(n, ast.Import) else [ast.alias(n.module or "")])
    }
    assert names <= {"numpy", "typing"}
