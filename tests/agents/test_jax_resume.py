"""Checkpoints and resume of the jax trainer: a resumed run is the uninterrupted run, bit for bit.

Every run here is a tiny stationkeeping program (4 environments x 8 steps per update, one RK4
step per decision); "straight" is one uninterrupted run of 6 updates of two seeds, and each
test stops a run somewhere (Ctrl-C inside a chunk, SIGTERM, a crash after a periodic
checkpoint, before the first chunk), resumes it, and compares every policy array and the
bytes of every ``metrics.csv`` with it.
"""

from __future__ import annotations

import json
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
import yaml
from safetensors.numpy import load_file

from opsrl.agents import jax_checkpoint, jax_ppo
from opsrl.agents.interrupt import Interrupted
from opsrl.cli import main
from opsrl.config import TrainConfig
from opsrl.tasks.base import ConfigError
from opsrl.xp import jax_numpy

jnp = jax_numpy()
import jax  # noqa: E402  (after jax_numpy() enabled float64)

ROLLOUT = 4 * 8
SMALL = {
    "n_envs": 4,
    "n_steps": 8,
    "n_minibatches": 2,
    "n_epochs": 2,
    "timesteps": 6 * ROLLOUT,
    "checkpoint_every": 0,
    "task_params": {"integrator_dt_s": 300.0},
}
BASE = TrainConfig(trainer="jax", **SMALL)
SEEDS = [0, 1]


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """Seeds 0 and 1, 6 updates, never stopped (chunks of 2 updates)."""
    out = tmp_path_factory.mktemp("jaxresume") / "straight"
    jax_ppo.train(BASE, out, seeds=SEEDS, progress=False, chunk=2)
    return out


def _same_run(a, b, dirs=("seed_0", "seed_1")):
    """Every member's policy arrays and metrics.csv bytes are equal."""
    for rel in dirs:
        wa, wb = (
            load_file(str(a / rel / "policy.safetensors")),
            load_file(str(b / rel / "policy.safetensors")),
        )
        assert sorted(wa) == sorted(wb)
        for k in wa:
            np.testing.assert_array_equal(wb[k], wa[k], err_msg=f"{rel} {k}")
        assert (b / rel / "metrics.csv").read_bytes() == (a / rel / "metrics.csv").read_bytes()


def _stop_at(monkeypatch, n_chunks, exc):
    """Make the chunk function raise ``exc`` at its ``n_chunks + 1``-th real chunk."""
    session = jax_ppo._session
    calls = []

    def patched(configs, out, program, **kw):
        def v_chunk(r, k):
            if k:
                if len(calls) == n_chunks:
                    raise exc
                calls.append(k)
            return program.v_chunk(r, k)

        return session(configs, out, program._replace(v_chunk=v_chunk), **kw)

    monkeypatch.setattr(jax_ppo, "_session", patched)


def _status(run):
    return json.loads((run / "status.json").read_text())


def test_ctrl_c_inside_a_chunk_saves_a_checkpoint_that_resumes_bit_for_bit(
    straight, tmp_path, monkeypatch
):
    out = tmp_path / "run"
    _stop_at(monkeypatch, 2, KeyboardInterrupt())  # Ctrl-C during the 3rd chunk of 2 updates
    with pytest.raises(Interrupted) as e:
        jax_ppo.train(BASE, out, seeds=SEEDS, progress=False, chunk=2)
    assert e.value.checkpoint_timesteps == 4 * ROLLOUT and e.value.exit_code == 130
    assert e.value.run_dir == out
    st = _status(out)
    assert (st["status"], st["num_timesteps"], st["checkpoint"]) == ("interrupted", 128, True)
    state = jax_checkpoint.read_state(out / "checkpoint.safetensors")
    assert (state["n_updates"], state["num_timesteps"]) == (4, 128)
    for s in SEEDS:  # what was trained is on disk, evaluable, before any resume
        assert (out / f"seed_{s}" / "metrics.csv").read_text().count("\n") == 1 + 4
        assert (out / f"seed_{s}" / "policy.safetensors").exists()
    monkeypatch.undo()
    res = jax_ppo.train_members(
        jax_ppo.stored_members(out), out, progress=False, chunk=2, resume=True
    )
    assert res["num_timesteps"] == 6 * ROLLOUT and res["trained_timesteps"] == 2 * ROLLOUT
    assert _status(out)["status"] == "done"
    _same_run(straight, out)


def test_a_crash_resumes_from_the_last_periodic_checkpoint(straight, tmp_path, monkeypatch, capsys):
    """checkpoint_every=96 steps, chunks of 64: checkpoints at whole chunks (128 steps); a
    crash (no Ctrl-C: no final checkpoint) in the 3rd chunk leaves the one of step 128."""
    out = tmp_path / "run"
    _stop_at(monkeypatch, 2, RuntimeError("boom"))
    with pytest.raises(RuntimeError, match="boom"):
        jax_ppo.train(BASE.replace(checkpoint_every=96), out, seeds=SEEDS, progress=False, chunk=2)
    st = _status(out)
    assert (st["status"], st["num_timesteps"], st["checkpoint"]) == ("running", 128, True)
    assert jax_checkpoint.read_state(out / "checkpoint.safetensors")["n_updates"] == 4
    monkeypatch.undo()
    members = jax_ppo.stored_members(out)
    assert [(c.seed, c.checkpoint_every) for c in members] == [(0, 96), (1, 96)]
    capsys.readouterr()
    jax_ppo.train_members(members, out, progress=True, chunk=2, resume=True)
    bar = capsys.readouterr().err  # the progress bar: updates of the whole run, an ETA
    assert "6/6 updates" in bar and "192 steps" in bar and "ETA" in bar, bar
    _same_run(straight, out)


def test_interrupt_before_the_first_chunk_resumes_from_step_0(straight, tmp_path, monkeypatch):
    out = tmp_path / "run"
    _stop_at(monkeypatch, 0, Interrupted(signal.SIGTERM))
    with pytest.raises(Interrupted) as e:
        jax_ppo.train(BASE, out, seeds=SEEDS, progress=False, chunk=2)
    assert e.value.checkpoint_timesteps is None and e.value.exit_code == 143
    st = _status(out)
    assert (st["status"], st["num_timesteps"], st["checkpoint"]) == ("interrupted", 0, False)
    assert not (out / "checkpoint.safetensors").exists()
    monkeypatch.undo()
    said = []
    jax_ppo.train_members(
        jax_ppo.stored_members(out), out, progress=False, chunk=2, resume=True, report=said.append
    )
    assert said == [
        f"resuming {out} from step 0 (no checkpoint.safetensors yet); training to 192 timesteps"
    ]
    _same_run(straight, out)


def test_cli_resume_with_more_timesteps_continues_to_the_straight_run(straight, tmp_path, capsys):
    """3 updates of seeds 0-1, then ``opsrl train --resume DIR --timesteps 192``: the straight
    6-update run (with another chunk length too: 2 updates per chunk, then 6)."""
    out = tmp_path / "run"
    jax_ppo.train(BASE.replace(timesteps=3 * ROLLOUT), out, seeds=SEEDS, progress=False, chunk=2)
    assert jax_checkpoint.read_state(out / "checkpoint.safetensors")["n_updates"] == 3
    resume = ["train", "--resume", str(out), "--no-progress"]
    assert main([*resume, "--timesteps", str(6 * ROLLOUT)]) == 0
    err = capsys.readouterr().err
    assert f"resuming {out} at step 96; training to 192 timesteps" in err, err
    assert "x 96 steps (192 in all)" in err
    assert yaml.safe_load((out / "config.yaml").read_text())["timesteps"] == 192
    assert [c.timesteps for c in jax_ppo.stored_members(out)] == [192, 192]
    _same_run(straight, out)
    assert main(resume) == 0  # nothing left to train: the run stays as it is
    assert "x 0 steps (192 in all)" in capsys.readouterr().err
    _same_run(straight, out)


def test_cli_resume_refuses_changes_and_damaged_checkpoints(straight, tmp_path, capsys):
    d = tmp_path / "run"
    shutil.copytree(straight, d)
    (d / ".opsrl.lock").unlink(missing_ok=True)
    ckpt = d / "checkpoint.safetensors"
    before = {p: p.read_bytes() for p in (ckpt, d / "config.yaml", d / "members.json")}
    for flags, needle in (
        (["--seed", "3"], "seed=3 (stored: 0)"),
        (["--seeds", "0-2"], "drop --seeds"),
        (["--grid", "gamma=0.9,0.99"], "drop --grid"),
        (["--force"], "--force would replace it"),
        (["--n-envs", "8"], "n_envs=8 (stored: 4)"),
    ):
        assert main(["train", "--resume", str(d), "--no-progress", *flags]) == 2, flags
        assert needle in capsys.readouterr().err
    data = before[ckpt]
    flipped = data[:-100] + bytes(b ^ 0xFF for b in data[-100:-92]) + data[-92:]
    for damage in (b"", data[:1000], flipped):
        ckpt.write_bytes(damage)
        assert main(["train", "--resume", str(d), "--timesteps", "256", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"checkpoint='{ckpt}'" in err and err.count("\n") == 1, err
    ckpt.write_bytes(data)
    for p, b in before.items():  # a refused resume writes nothing
        assert p == ckpt or p.read_bytes() == b
    with pytest.raises(ConfigError, match=r"member 1 differs.*gamma=0.9"):
        members = jax_ppo.stored_members(d)
        jax_ppo.train_members([members[0], members[1].replace(gamma=0.9)], d, resume=True)
    (d / "members.json").unlink()
    assert main(["train", "--resume", str(d), "--no-progress"]) == 2
    assert "holds no members.json" in capsys.readouterr().err


def test_a_checkpoint_of_another_program_is_refused_naming_the_file(straight, tmp_path):
    """The stored leaves are checked against the program's freshly traced Runner: another
    n_envs (shapes), or a Runner with one more field, is a ConfigError naming the file."""
    path = straight / "checkpoint.safetensors"
    cfg = BASE.replace(n_envs=8)
    env, shield = jax_ppo.make_env(cfg)
    init = jax_ppo.make_parts(cfg, env, shield).init
    keys = jax_ppo._member_keys([cfg, cfg.replace(seed=1)])
    template = jax.eval_shape(lambda k: jax.lax.map(init, k), keys)
    with pytest.raises(ConfigError, match=r"env\.state\.x_true float64\[2, 8, 6\]") as e:
        jax_checkpoint.load(path, template)
    assert e.value.value == str(path)
    with pytest.raises(ConfigError, match="this program has"):
        jax_checkpoint.load(path, (template, jnp.zeros(3)))


def test_pytree_round_trip_with_rbg_keys_and_metrics(tmp_path):
    """Any pytree: keys go to uint32 words and back (same draws), dtypes and shapes kept."""
    keys = jnp.stack([jax.random.key(s, impl="rbg") for s in (3, 4)])
    tree = {"a": jnp.arange(6.0).reshape(2, 3), "k": keys, "n": (jnp.int32(7), jnp.ones(2, bool))}
    tree = jax.jit(lambda t: {**t, "w": 0.5})(tree)  # a Python number: a weakly typed leaf
    assert tree["w"].weak_type
    path = tmp_path / "c.safetensors"
    metrics = {"loss": np.arange(6, dtype=np.float32).reshape(2, 3)}
    jax_checkpoint.save(path, tree, metrics, {"n_updates": 3})
    got, m, state = jax_checkpoint.load(path, jax.eval_shape(lambda: tree))
    assert state == {"n_updates": 3}
    np.testing.assert_array_equal(m["loss"], metrics["loss"])
    assert got["n"][0].dtype == jnp.int32 and got["n"][1].dtype == bool
    assert got["w"].weak_type and (jnp.float32(1) * got["w"]).dtype == jnp.float32
    assert not got["a"].weak_type
    np.testing.assert_array_equal(got["a"], tree["a"])
    draw = jax.vmap(lambda k: jax.random.uniform(k, (4,)))
    np.testing.assert_array_equal(draw(got["k"]), draw(keys))
    assert str(got["k"].dtype) == "key<rbg>"
    with pytest.raises(
        ConfigError, match=r"is \['k'\] key<rbg>\[2, 4\].*needs \['k'\] key<fry>\[2, 2\]"
    ):
        threefry = {**tree, "k": jnp.stack([jax.random.key(0), jax.random.key(1)])}
        jax_checkpoint.load(path, jax.eval_shape(lambda: threefry))
    with pytest.raises(ConfigError, match="metrics loss do not hold 2 updates"):
        jax_checkpoint.save(path, tree, metrics, {"n_updates": 2})
        jax_checkpoint.load(path, jax.eval_shape(lambda: tree))


def test_a_grid_run_resumes_bit_for_bit(tmp_path, monkeypatch):
    """``--grid ent_coef=0,0.1``: the traced hyperparameters are part of the checkpointed
    Runner, and members.json brings back the member_<k> layout and settings."""
    cfg = BASE.replace(timesteps=4 * ROLLOUT)
    grid = {"ent_coef": [0.0, 0.1]}
    jax_ppo.train(cfg, tmp_path / "straight", seeds=[0], grid=grid, progress=False, chunk=2)
    out = tmp_path / "run"
    _stop_at(monkeypatch, 1, KeyboardInterrupt())
    with pytest.raises(Interrupted) as e:
        jax_ppo.train(cfg, out, seeds=[0], grid=grid, progress=False, chunk=2)
    assert e.value.checkpoint_timesteps == 2 * ROLLOUT
    monkeypatch.undo()
    members = jax_ppo.stored_members(out)
    assert [(c.ent_coef, c.seed) for c in members] == [(0.0, 0), (0.1, 0)]
    res = jax_ppo.train_members(members, out, progress=False, chunk=2, resume=True)
    assert res["grid"] == grid and [m["dir"] for m in res["members"]] == ["member_0", "member_1"]
    _same_run(tmp_path / "straight", out, dirs=("member_0", "member_1"))


@pytest.mark.slow
def test_a_real_sigint_mid_run_resumes_to_the_straight_run(tmp_path, capsys):
    """``python -m opsrl.cli train --trainer jax`` stopped by SIGINT at some chunk: exit 130,
    the message names the checkpoint, and its resume equals one straight run of that length
    (chunks of 32 updates in all three programs)."""
    import os
    import subprocess
    import sys
    import time

    import opsrl

    src = str(Path(opsrl.__file__).resolve().parents[1])
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({**SMALL, "timesteps": 10**6, "checkpoint_every": 2048}))
    run = tmp_path / "run"
    argv = ["train", "--trainer", "jax", "--seeds", "0-1", "--config", str(cfg), "--no-progress"]
    p = subprocess.Popen(
        [sys.executable, "-m", "opsrl.cli", *argv, "--out", str(run)],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": src},
    )
    try:
        t0 = time.monotonic()
        while not ((run / "status.json").exists() and _status(run).get("checkpoint")):
            assert time.monotonic() - t0 < 300 and p.poll() is None, "no checkpoint"
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 130, err
    saved = jax_checkpoint.read_state(run / "checkpoint.safetensors")["num_timesteps"]
    assert f"interrupted by SIGINT: checkpoint of step {saved:,} saved in {run}" in err, err
    assert "Traceback" not in err and _status(run)["status"] == "interrupted"
    total = saved + 2048
    assert main(["train", "--resume", str(run), "--timesteps", str(total), "--no-progress"]) == 0
    jax_ppo.train(BASE.replace(timesteps=total), tmp_path / "straight", seeds=SEEDS, progress=False)
    _same_run(tmp_path / "straight", run)


def test_a_subspace_run_resumes_in_its_subspace(tmp_path, monkeypatch):
    """members.json records subspace_dim / projection; the resumed run is the straight one."""
    sub = {"subspace_dim": 40, "projection": "fastfood"}
    cfg = BASE.replace(timesteps=4 * ROLLOUT)
    straight = tmp_path / "straight"
    jax_ppo.train(cfg, straight, seeds=SEEDS, progress=False, chunk=2, **sub)
    run = tmp_path / "run"
    _stop_at(monkeypatch, 1, KeyboardInterrupt())
    with pytest.raises(Interrupted):
        jax_ppo.train(cfg, run, seeds=SEEDS, progress=False, chunk=2, **sub)
    monkeypatch.undo()
    assert jax_ppo.stored_subspace(run) == sub
    res = jax_ppo.train_members(
        jax_ppo.stored_members(run), run, progress=False, chunk=2, resume=True,
        **jax_ppo.stored_subspace(run),
    )  # fmt: skip
    assert res["subspace"]["d"] == 40 and res["subspace"]["projection"] == "fastfood"
    _same_run(straight, run)
