"""The run directory (opsrl.agents.rundir): data-only checkpoints, marker, lock, resume."""

from __future__ import annotations

import json
import signal

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from stable_baselines3 import PPO

from opsrl.agents import ppo, rundir
from opsrl.agents.policy import SB3Policy
from opsrl.config import TrainConfig
from opsrl.tasks.base import ConfigError

SMALL = {"timesteps": 2048, "n_envs": 8, "n_steps": 64, "checkpoint_every": 0}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One finished 2,048-step run with the optional SB3 export (shared, read-only)."""
    out = tmp_path_factory.mktemp("trained") / "run"
    ppo.train(TrainConfig(**SMALL), out, progress=False, export_sb3=True)
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(rundir.LOCK))
    return dst


def test_round_trip_gives_the_same_actions_as_stable_baselines3s_own_file(trained):
    _, ours = ppo.load_run(trained)
    theirs = PPO.load(trained / "model.zip", device="cpu")  # our own, trusted export
    obs = np.random.default_rng(0).normal(0.0, 2.0, size=(1000, 4)).astype(np.float32)
    a = SB3Policy(ours).act(obs, np.zeros(1000, dtype=np.int64))
    b = SB3Policy(theirs).act(obs, np.zeros(1000, dtype=np.int64))
    np.testing.assert_array_equal(a, b)
    assert len(set(a.tolist())) > 1  # the comparison is not between two constant policies
    with torch.no_grad():
        t = torch.as_tensor(obs)
        np.testing.assert_array_equal(
            ours.policy.predict_values(t).numpy(), theirs.policy.predict_values(t).numpy()
        )
    for k, v in theirs.policy.optimizer.state_dict()["state"].items():
        mine = ours.policy.optimizer.state_dict()["state"][k]
        for name in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(v[name], mine[name]), (k, name)


def test_resume_reaches_the_timesteps_changes_the_tensors_and_is_reproducible(trained, tmp_path):
    before = ppo.load_run(trained)[1].policy.state_dict()
    cfg = TrainConfig(**{**SMALL, "timesteps": 3000})
    runs = []
    for name in ("a", "b"):
        d = _copy(trained, tmp_path / name)
        res = ppo.train(cfg, d, progress=False, resume=True)
        assert res["num_timesteps"] == 3072 and res["trained_timesteps"] == 1024
        assert yaml.safe_load((d / "config.yaml").read_text())["timesteps"] == 3000
        runs.append(ppo.load_run(d)[1].policy.state_dict())
        m = pd.read_csv(d / "metrics.csv")
        assert m["time/total_timesteps"].tolist() == list(range(512, 3073, 512))
        assert m["time/iterations"].tolist() == list(range(1, 7))
        assert m["time/time_elapsed"].is_monotonic_increasing
        assert m["train/n_updates"].dropna().tolist() == list(range(4, 21, 4))
    assert any(not torch.equal(before[k], runs[0][k]) for k in before)
    for k in before:
        assert torch.equal(runs[0][k], runs[1][k]), k


def test_resume_without_a_checkpoint_starts_again_from_step_0(tmp_path):
    out = tmp_path / "run"
    ppo.train(TrainConfig(**SMALL), out, progress=False)
    (out / rundir.CHECKPOINT).unlink()  # as if killed before the first update
    res = ppo.train(TrainConfig(**SMALL), out, progress=False, resume=True)
    assert res["num_timesteps"] == 2048
    m = pd.read_csv(out / "metrics.csv")
    assert m["time/total_timesteps"].tolist() == [512, 1024, 1536, 2048]


@pytest.mark.parametrize(
    "damage",
    ["empty", "truncated", "flipped", "pickle", "header"],
)
def test_damaged_checkpoint_is_one_clear_error(trained, tmp_path, damage):
    d = _copy(trained, tmp_path / "run")
    path = d / rundir.CHECKPOINT
    data = bytearray(path.read_bytes())
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "truncated":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif damage == "flipped":
        data[-100] ^= 0xFF  # inside the tensor data: only the SHA-256 notices
        path.write_bytes(bytes(data))
    elif damage == "pickle":
        import pickle

        path.write_bytes(pickle.dumps({"policy": 1}))
    else:
        data[8:12] = b"\x00\xff\x00\xff"
        path.write_bytes(bytes(data))
    with pytest.raises(ConfigError) as e:
        ppo.load_run(d)
    assert e.value.field == "checkpoint" and str(path) in str(e.value)
    with pytest.raises(ConfigError):
        ppo.train(TrainConfig(**SMALL), d, progress=False, resume=True)


def test_a_run_with_only_pickles_is_refused_not_loaded(trained, tmp_path):
    d = _copy(trained, tmp_path / "run")
    (d / rundir.CHECKPOINT).unlink()
    with pytest.raises(ConfigError, match=r"never loads model.zip \(stable-baselines3 pickles"):
        ppo.load_run(d)


def test_edited_config_yaml_is_refused_naming_the_field(trained, tmp_path):
    d = _copy(trained, tmp_path / "run")
    raw = yaml.safe_load((d / "config.yaml").read_text())
    (d / "config.yaml").write_text(yaml.safe_dump({**raw, "net_arch": [32, 32]}))
    with pytest.raises(ConfigError, match=r"net_arch=\[32, 32\] \(checkpoint: \[64, 64\]\)"):
        ppo.load_run(d)
    # Even if the checkpoint's own record agreed, tensors that do not fit are named.
    cfg = TrainConfig(**{**SMALL, "net_arch": (32, 32)})
    model = ppo.build_model(cfg, None, 0)
    tensors, _ = rundir.load_checkpoint(d)
    with pytest.raises(ConfigError, match="do not fit"):
        ppo._load_tensors(model, tensors, "x")


def test_library_resume_refuses_a_changed_config(trained, tmp_path):
    d = _copy(trained, tmp_path / "run")
    with pytest.raises(ConfigError, match="seed=5"):
        ppo.train(TrainConfig(**{**SMALL, "seed": 5}), d, progress=False, resume=True)


def test_force_replaces_only_opsrl_directories(tmp_path):
    user = tmp_path / "thesis"
    user.mkdir()
    (user / "thesis.tex").write_text("years of work")
    for force in (False, True):
        with pytest.raises(ConfigError, match="not an opsrl run directory"):
            ppo.train(TrainConfig(**SMALL), user, progress=False, force=force)
    assert (user / "thesis.tex").read_text() == "years of work"
    assert sorted(p.name for p in user.iterdir()) == ["thesis.tex"]

    run = tmp_path / "run"
    cfg = TrainConfig(**{**SMALL, "timesteps": 512})
    ppo.train(cfg, run, progress=False)
    with pytest.raises(ConfigError, match="pass --force"):
        ppo.train(cfg, run, progress=False)
    (run / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match=r"opsrl did not write \(notes.txt\)"):
        ppo.train(cfg, run, progress=False, force=True)
    assert (run / "notes.txt").exists() and (run / rundir.CHECKPOINT).exists()
    (run / "notes.txt").unlink()
    assert ppo.train(cfg, run, progress=False, force=True)["status"] == "done"


def test_a_locked_run_directory_is_refused_and_never_deleted(tmp_path):
    run = tmp_path / "run"
    cfg = TrainConfig(**{**SMALL, "timesteps": 512})
    ppo.train(cfg, run, progress=False)
    before = (run / rundir.CHECKPOINT).read_bytes()
    with rundir.RunLock(run):  # another writer holds it (a separate lock file descriptor)
        for kwargs in ({"force": True}, {"resume": True}):
            with pytest.raises(ConfigError, match="another opsrl process"):
                ppo.train(cfg, run, progress=False, **kwargs)
    assert (run / rundir.CHECKPOINT).read_bytes() == before
    assert rundir.read_status(run)["status"] == "done"


def test_interrupt_before_the_first_update_saves_nothing_and_says_so(tmp_path, monkeypatch):
    def interrupt(self):
        raise ppo.Interrupted(signal.SIGTERM)

    monkeypatch.setattr(ppo._Checkpoint, "_on_step", interrupt)
    out = tmp_path / "run"
    with pytest.raises(ppo.Interrupted) as e:
        ppo.train(TrainConfig(**SMALL), out, progress=False)
    assert e.value.checkpoint_timesteps is None and e.value.exit_code == 143
    assert not (out / rundir.CHECKPOINT).exists()
    assert rundir.read_status(out)["status"] == "interrupted"
    monkeypatch.undo()
    assert ppo.train(TrainConfig(**SMALL), out, progress=False, resume=True)["status"] == "done"


def test_a_second_signal_while_saving_does_not_interrupt_the_save(tmp_path, monkeypatch):
    """Double Ctrl-C: the second one arrives while the checkpoint is written.

    Afterwards the SIGINT handler found before training is back. A handler of the test's own
    is installed first, so the check does not depend on what the process inherited: started
    with SIGINT ignored (``cmd &`` in a non-interactive shell, some CI runners) it finds
    SIG_IGN, not Python's ``default_int_handler``.
    """
    real_save = rundir.save_checkpoint
    calls = []

    def save_with_second_signal(*a, **k):
        calls.append(1)
        signal.raise_signal(signal.SIGINT)  # handled (deferred) inside the save
        return real_save(*a, **k)

    original = ppo._Checkpoint._on_step

    def interrupt(self):
        if self.num_timesteps >= 1100:
            signal.raise_signal(signal.SIGINT)
        return original(self)

    monkeypatch.setattr(ppo._Checkpoint, "_on_step", interrupt)
    monkeypatch.setattr(rundir, "save_checkpoint", save_with_second_signal)
    out = tmp_path / "run"

    def before(signum, frame):  # the handler training must restore
        raise AssertionError("SIGINT reached the handler installed before training")

    inherited = signal.signal(signal.SIGINT, before)
    try:
        with pytest.raises(ppo.Interrupted) as e:
            ppo.train(TrainConfig(**SMALL), out, progress=False)
        restored = signal.getsignal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert calls and e.value.checkpoint_timesteps == 1024
    tensors, state = rundir.load_checkpoint(out)
    assert state["num_timesteps"] == 1024
    assert not list(out.glob(".*.tmp"))
    assert restored is before


def test_metrics_are_cut_back_to_the_checkpoint(tmp_path):
    out = tmp_path / "run"
    ppo.train(TrainConfig(**SMALL), out, progress=False)
    m = out / "metrics.csv"
    lines = m.read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    col = header.index("time/total_timesteps")
    row = ["" for _ in header]
    row[col] = "2560"
    m.write_text("".join(lines) + ",".join(row) + "\n" + lines[1][:5])  # a row and a torn one
    assert rundir.cut_metrics(out, 2048) == 4
    assert m.read_text() == "".join(lines)


def test_status_marker_and_results(trained):
    st = json.loads((trained / "status.json").read_text())
    assert st["schema"] == "opsrl-run/1" and st["status"] == "done"
    assert st["num_timesteps"] == 2048 and st["checkpoint"] is True
    res = json.loads((trained / "results.json").read_text())
    assert res["schema"] == "opsrl-results/2" and res["trainer"] == "sb3"
    (m,) = res["members"]
    assert m["episodes"] > 0 and 0.0 <= m["failure_rate"] <= 1.0
    assert -1.0 <= m["final_train_reward"] <= 1.0 and m["policy"] == "checkpoint.safetensors"


def test_rollout_steps_rounds_up_to_whole_rollouts():
    cfg = TrainConfig(**{**SMALL, "timesteps": 3000})
    assert ppo.rollout_steps(cfg) == 3072  # ceil(3000 / 512) * 512
    assert ppo.rollout_steps(cfg, 2048) == 1024
    assert ppo.rollout_steps(cfg, 3072) == 0


def test_progress_bar_total_is_what_is_trained(tmp_path, monkeypatch):
    """SB3's bar counts to ``learn``'s total: opsrl hands it the rounded-up steps."""
    from stable_baselines3.common import callbacks

    seen = {}

    class Bar:
        def __init__(self, total):
            self.total, self.n = total, 0

        def update(self, k):
            self.n += k

        def refresh(self):
            pass

        def close(self):
            seen["bar"] = self

    def start(self):
        self.pbar = Bar(self.locals["total_timesteps"] - self.model.num_timesteps)

    monkeypatch.setattr(callbacks.ProgressBarCallback, "_on_training_start", start)
    msgs = []
    cfg = TrainConfig(**{**SMALL, "timesteps": 1500})
    ppo.train(cfg, tmp_path / "run", progress=True, report=msgs.append)
    assert seen["bar"].total == seen["bar"].n == 1536  # ceil(1500 / 512) * 512
    assert "rounded up from 1,500 to whole rollouts of 8 environments x 64 steps" in msgs[0]


def test_resume_adds_columns_and_carries_the_pending_update_metrics(tmp_path):
    """512 steps: no episode has ended (they last 100 decisions), so the first session's
    metrics.csv lacks rollout/ep_rew_mean and the resumed session adds the column; the first
    update's train/* values, logged after its row, land in the resumed session's first row."""
    out = tmp_path / "run"
    cfg = TrainConfig(**{**SMALL, "timesteps": 512})
    ppo.train(cfg, out, progress=False)
    assert "rollout/ep_rew_mean" not in (out / "metrics.csv").read_text().splitlines()[0]
    ppo.train(cfg.replace(timesteps=2048), out, progress=False, resume=True)
    m = pd.read_csv(out / "metrics.csv")
    assert m["time/total_timesteps"].tolist() == [512, 1024, 1536, 2048]
    assert m["train/n_updates"].tolist()[1:] == [4, 8, 12] and np.isnan(m["train/n_updates"][0])
    assert np.isnan(m["rollout/ep_rew_mean"][0]) and m["rollout/ep_rew_mean"].notna().any()
