"""PPO training, checkpoints, resume, evaluation and CLI error handling."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from stable_baselines3 import PPO

from opsrl.agents import ppo
from opsrl.agents.evaluate import evaluate
from opsrl.agents.policy import SB3Policy, baseline_policy
from opsrl.cli import main
from opsrl.config import TrainConfig, from_dict

SMALL = {"timesteps": 3072, "n_envs": 8, "n_steps": 64, "checkpoint_every": 0}


def test_short_ppo_run_writes_loadable_model(tmp_path):
    out = tmp_path / "run"
    res = ppo.train(TrainConfig(**SMALL), out, progress=False)
    assert res["status"] == "done" and res["num_timesteps"] >= 3072
    for name in ("config.yaml", "checkpoint.safetensors", "metrics.csv", "results.json"):
        assert (out / name).exists(), name
    assert not (out / "model.zip").exists()  # the pickle-based SB3 export is opt-in
    assert any((out / "tb").iterdir())
    metrics = pd.read_csv(out / "metrics.csv")
    assert metrics["time/total_timesteps"].max() >= 3072
    cfg, model = ppo.load_run(out)
    assert cfg.timesteps == 3072 and isinstance(model, PPO)
    r = evaluate(SB3Policy(model), "stationkeep", episodes=4, ic="demo")
    assert len(r.returns) == 4 and all(-1.0 <= x <= 1.0 for x in r.returns)


def test_same_seed_same_training(tmp_path):
    cfg = TrainConfig(**{**SMALL, "timesteps": 1024})
    a = ppo.train(cfg, tmp_path / "a", progress=False)
    b = ppo.train(cfg, tmp_path / "b", progress=False)
    assert a["num_timesteps"] == b["num_timesteps"]
    pa = ppo.load_run(tmp_path / "a")[1].policy.state_dict()
    pb = ppo.load_run(tmp_path / "b")[1].policy.state_dict()
    for k in pa:
        assert (pa[k] == pb[k]).all(), k


def test_interrupt_saves_checkpoint_and_resume_continues(tmp_path, monkeypatch):
    out = tmp_path / "run"
    original = ppo._Checkpoint._on_step

    def interrupt(self):
        if self.num_timesteps >= 1024:
            raise ppo.Interrupted(signal.SIGINT)
        return original(self)

    monkeypatch.setattr(ppo._Checkpoint, "_on_step", interrupt)
    cfg = TrainConfig(**SMALL)
    with pytest.raises(ppo.Interrupted) as info:
        ppo.train(cfg, out, progress=False)
    # Rollouts of 8 x 64 = 512: step 1024 is the last of rollout 2, so the last rollout
    # boundary (after the first update) is step 512, and that is what the checkpoint holds.
    assert info.value.checkpoint_timesteps == 512 and info.value.exit_code == 130
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "interrupted" and status["num_timesteps"] == 512
    assert pd.read_csv(out / "metrics.csv")["time/total_timesteps"].tolist() == [512]
    monkeypatch.setattr(ppo._Checkpoint, "_on_step", original)
    res = ppo.train(cfg, out, progress=False, resume=True)
    assert res["status"] == "done" and res["num_timesteps"] == 3072
    metrics = pd.read_csv(out / "metrics.csv")  # one file, continued
    assert metrics["time/total_timesteps"].tolist() == list(range(512, 3073, 512))
    assert metrics["time/iterations"].tolist() == list(range(1, 7))


def test_baselines_evaluate():
    r = evaluate(baseline_policy("always-science", 3), "stationkeep", episodes=5, ic="demo")
    assert r.failure_rate == 1.0 and r.mean < -0.99  # fails on the control-error bound
    assert set(r.failures) == {"control_error"}


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "opsrl.cli", *args], capture_output=True, text=True, cwd=cwd
    )


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--task", "venus"], "task='venus'"),
        (["--timesteps", "-5"], "timesteps=-5"),
        (["--timesteps", "1.5"], "--timesteps"),
        (["--obs-model", "pixels"], "obs_model='pixels'"),
    ],
)
def test_cli_bad_input_exit_2_and_no_run_dir(tmp_path, args, needle):
    out = tmp_path / "run"
    p = _cli("train", *args, "--out", str(out), "--no-progress")
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr
    assert not out.exists()


def test_cli_bad_yaml_and_nan_parameter(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("timesteps: 100\n  gamma: [0.9\n")
    assert main(["train", "--config", str(bad), "--out", str(tmp_path / "r1")]) == 2
    nan = tmp_path / "nan.yaml"
    nan.write_text("timesteps: 100\ntask_params:\n  j2_scale: .nan\n")
    p = _cli("train", "--config", str(nan), "--out", str(tmp_path / "r2"))
    assert p.returncode == 2 and "j2_scale=nan" in p.stderr
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("timestep: 100\n")
    p = _cli("train", "--config", str(unknown), "--out", str(tmp_path / "r3"))
    assert p.returncode == 2 and "timestep=100" in p.stderr
    assert not any((tmp_path / r).exists() for r in ("r1", "r2", "r3"))
    p = _cli("train", "--config", str(bad), "--out", str(tmp_path / "r4"))
    assert "line 2" in p.stderr


def test_cli_refuses_to_overwrite(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["train", "--timesteps", "100", "--out", str(out), "--no-progress"]) == 2
    assert (out / "keep.txt").exists()


def test_cli_evaluate_baseline(capsys):
    assert main(["evaluate", "--policy", "always-science", "--episodes", "3", "--ic", "demo"]) == 0
    assert "always-science" in capsys.readouterr().out
    assert main(["evaluate", "--policy", "greedy", "--episodes", "3"]) == 2


def test_config_round_trip(tmp_path):
    cfg = TrainConfig(seed=3, net_arch=(32, 32), task_params={"j2_scale": 2.0})
    cfg.save(tmp_path / "c.yaml")
    from opsrl.config import load_yaml

    assert from_dict(load_yaml(Path(tmp_path / "c.yaml"))) == cfg
    assert cfg.batch_size == 24 * 64 // 4
