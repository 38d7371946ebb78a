"""The command line around run directories: bad input, data safety, security, interruptions.

The fault-injection tests run real ``python -m opsrl.cli train`` processes and send them
SIGTERM, SIGINT and SIGKILL.
"""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import cloudpickle
import pandas as pd
import pytest
import yaml

import opsrl
from opsrl.agents import ppo, rundir
from opsrl.cli import build_parser, main
from opsrl.config import TrainConfig

SRC = str(Path(opsrl.__file__).resolve().parents[1])
ENV = {**os.environ, "PYTHONPATH": SRC}
SMALL = ["--n-envs", "8", "--no-progress"]


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "opsrl.cli", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout,
    )


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "opsrl.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )


def _wait(pred, what: str, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    cfg = TrainConfig(timesteps=512, n_envs=8, checkpoint_every=0)
    ppo.train(cfg, out, progress=False, export_sb3=True)
    return out


def _nothing_written(*paths: Path) -> bool:
    return not any(p.exists() for p in paths)


# --- every bad input: one message, exit 2, nothing written ---------------------------------


@pytest.mark.parametrize(
    "content,needle",
    [
        (bytes(range(256)) * 8, "not a text (UTF-8) YAML file"),
        (b"timesteps: 100\x00\x01\n", "not a text YAML file"),
        (b"task_params: {j2_scale: ten}\n", "j2_scale='ten': must be a number"),
        (b'task_params: {j2_scale: "10"}\n', "j2_scale='10': must be a number"),
        (b"task_params: {j2_scale: true}\n", "j2_scale=True: must be a number"),
        (b"net_arch: 64\n", "net_arch=64: must be a list of positive layer widths"),
        (b"net_arch: [64, true]\n", "net_arch=(64, True)"),
        (b"shield: 'yes'\n", "shield='yes': must be true or false"),
        (b"shield_lambda: high\n", "shield_lambda='high': must be a number"),
        (b"timesteps: 1000000000000\n", "timesteps=1000000000000: must be <= 1,000,000,000"),
    ],
)
def test_bad_config_files(tmp_path, capsys, content, needle):
    cfg = tmp_path / "c.yaml"
    cfg.write_bytes(content)
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), *SMALL]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1, err
    assert _nothing_written(out)


def test_huge_requests_state_their_limit(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--timesteps", str(10**12), "--out", str(out), *SMALL]) == 2
    err = capsys.readouterr().err
    assert "must be <= 1,000,000,000" in err and "16,340 h" in err  # 1e12 / 17,000 / 3,600
    assert main(["evaluate", "--policy", "random", "--episodes", str(10**10)]) == 2
    assert "must be in [1, 1,000,000]" in capsys.readouterr().err
    assert _nothing_written(out)


def test_empty_config_says_defaults_are_used(tmp_path, capsys):
    cfg = tmp_path / "empty.yaml"
    cfg.write_text("# nothing here\n")
    out = tmp_path / "run"
    args = ["train", "--config", str(cfg), "--timesteps", "1024", "--out", str(out), *SMALL]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "is empty: using the default configuration" in err
    assert "last " in err and "training episodes" in err and "failure rate" in err
    assert f"tensorboard --logdir {out / 'tb'}" in err
    assert yaml.safe_load((out / "config.yaml").read_text())["n_steps"] == 64


def _read_only_dir(tmp_path: Path) -> Path:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        (ro / "probe").write_text("")
    except OSError:
        return ro
    (ro / "probe").unlink()  # root writes anywhere: use a directory the kernel refuses
    return Path("/sys")


def test_unusable_out_directories(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    ro = _read_only_dir(tmp_path)
    for out, needle in (
        (f, "exists and is not a directory"),
        (f / "run", "is not a directory"),
        (ro / "run", "cannot write in"),
        (Path("/proc/opsrl-does-not-exist/run"), "cannot write in"),
    ):
        assert main(["train", "--timesteps", "512", "--out", str(out), *SMALL]) == 2, out
        err = capsys.readouterr().err
        assert needle in err and str(out) in err, err
        if out != f:
            assert not out.exists()
    assert f.read_text() == "x"


def test_resume_refuses_conflicting_flags_and_records_timesteps(run_dir, tmp_path, capsys):
    import shutil

    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    before = (d / rundir.CHECKPOINT).read_bytes()
    conflicting = tmp_path / "c.yaml"
    conflicting.write_text("net_arch: [32, 32]\nn_envs: 8\n")  # n_envs agrees: no conflict
    for flags, needle in (
        (["--seed", "3"], "seed=3 (stored: 0)"),
        (["--task", "leo"], "task='leo' (stored: 'stationkeep')"),
        (["--obs-model", "full"], "obs_model='full' (stored: 'ldr')"),
        (["--shield"], "shield=True (stored: False)"),
        (["--n-envs", "4", "--seed", "1"], "seed=1 (stored: 0), n_envs=4 (stored: 8)"),
        (["--force"], "--force would replace it"),
        (["--out", str(tmp_path / "other")], "drop --out"),
        (["--config", str(conflicting)], "net_arch=[32, 32] (stored: [64, 64])"),
    ):
        assert main(["train", "--resume", str(d), "--no-progress", *flags]) == 2, flags
        err = capsys.readouterr().err
        assert needle in err, err
    assert (d / rundir.CHECKPOINT).read_bytes() == before
    assert main(["train", "--resume", str(d), "--timesteps", "1024", "--no-progress"]) == 0
    assert yaml.safe_load((d / "config.yaml").read_text())["timesteps"] == 1024
    assert rundir.load_checkpoint(d)[1]["num_timesteps"] == 1024
    assert main(["train", "--resume", str(tmp_path), "--no-progress"]) == 2
    assert "not an opsrl run directory" in capsys.readouterr().err


def test_evaluate_refuses_options_it_would_ignore(run_dir, capsys):
    for flags, needle in (
        (["--task", "leo"], "task='leo'"),
        (["--obs-model", "full"], "obs_model='full'"),
        (["--policy", "heuristic"], "policy='heuristic'"),
    ):
        assert main(["evaluate", "--run", str(run_dir), "--episodes", "2", *flags]) == 2
        cap = capsys.readouterr()
        assert needle in cap.err and cap.out == "", cap.err
    same = ["--task", "stationkeep", "--obs-model", "ldr", "--episodes", "2"]
    assert main(["evaluate", "--run", str(run_dir), *same]) == 0


def test_evaluate_json_checked_before_evaluating(tmp_path, capsys):
    ro = _read_only_dir(tmp_path)
    for path, needle in (
        (ro / "r.json", "cannot write in"),
        (tmp_path / "missing" / "r.json", "does not exist"),
        (tmp_path, "is a directory"),
    ):
        args = ["evaluate", "--policy", "random", "--episodes", "2", "--json", str(path)]
        assert main(args) == 2
        cap = capsys.readouterr()
        assert needle in cap.err and cap.out == "", cap  # no table: nothing was evaluated
    good = tmp_path / "r.json"
    assert main(["evaluate", "--policy", "random", "--episodes", "2", "--json", str(good)]) == 0
    assert len(json.loads(good.read_text())["returns"]) == 2


@pytest.mark.parametrize("damage", ["zero", "truncated", "garbage"])
def test_damaged_checkpoint_for_evaluate_and_resume(run_dir, tmp_path, capsys, damage):
    import shutil

    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    path = d / rundir.CHECKPOINT
    data = path.read_bytes()
    path.write_bytes({"zero": b"", "truncated": data[:1000], "garbage": os.urandom(5000)}[damage])
    assert main(["evaluate", "--run", str(d), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert f"checkpoint='{path}'" in err and err.count("\n") == 1, err
    assert main(["train", "--resume", str(d), "--timesteps", "1024", "--no-progress"]) == 2
    assert f"checkpoint='{path}'" in capsys.readouterr().err
    assert path.stat().st_size < len(data) or damage == "garbage"


def test_edited_config_yaml_is_one_message_for_evaluate_and_resume(run_dir, tmp_path, capsys):
    import shutil

    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    raw = yaml.safe_load((d / "config.yaml").read_text())
    (d / "config.yaml").write_text(yaml.safe_dump({**raw, "net_arch": [32, 32]}))
    for args in (
        ["evaluate", "--run", str(d), "--episodes", "2"],
        ["train", "--resume", str(d), "--timesteps", "1024", "--no-progress"],
    ):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "net_arch=[32, 32] (checkpoint: [64, 64])" in err and err.count("\n") == 1, err
    assert rundir.load_checkpoint(d)[1]["num_timesteps"] == 512


def test_every_option_has_a_description_and_default():
    sub = next(a for a in build_parser()._actions if a.dest == "cmd")
    for name in ("train", "evaluate", "demo"):
        for action in sub.choices[name]._actions:
            if action.dest == "help":
                continue
            assert action.help, (name, action.dest)
            assert "default" in action.help or "required" in action.help, (name, action.dest)
    text = sub.choices["train"].format_help()
    assert "(default: 300000" in text and "rounded up to whole" in text
    assert "{demo,random}" in sub.choices["evaluate"].format_help()


# --- data safety --------------------------------------------------------------------------


def test_force_and_demo_never_delete_a_users_directory(tmp_path):
    user = tmp_path / "thesis"
    user.mkdir()
    (user / "thesis.tex").write_text("years of work")
    for args in (
        ["train", "--timesteps", "512", "--out", str(user), "--force", *SMALL],
        ["demo", "--timesteps", "512", "--out", str(user), "--no-progress"],
        ["demo", "--timesteps", "512", "--out", str(user), "--force", "--no-progress"],
    ):
        assert main(args) == 2, args
    assert [p.name for p in user.iterdir()] == ["thesis.tex"]
    assert (user / "thesis.tex").read_text() == "years of work"


def test_demo_replaces_an_opsrl_run_only_with_force(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["train", "--timesteps", "512", "--out", str(out), *SMALL]) == 0
    assert main(["demo", "--timesteps", "512", "--out", str(out), "--no-progress"]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["demo", "--timesteps", "512", "--out", str(out), "--force", "--no-progress"]) == 0
    results = json.loads((out / "demo_results.json").read_text())
    assert len(results) == 8 and results[0]["policy"] == "ppo"
    assert yaml.safe_load((out / "config.yaml").read_text())["n_envs"] == 24


# --- a run directory is data, never code ---------------------------------------------------


class _Touch:
    """Unpickling this creates a file: a stand-in for any code a pickle can run."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def _plant(zip_path: Path, marker: Path) -> None:
    with zipfile.ZipFile(zip_path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    payload = base64.b64encode(cloudpickle.dumps(_Touch(str(marker)))).decode()
    data["evil"] = {":type:": "<class 'object'>", ":serialized:": payload}
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(zip_path, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)


def test_planted_pickle_payload_is_never_executed(run_dir, tmp_path, capsys):
    import shutil

    from stable_baselines3 import PPO

    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    marker = tmp_path / "PWNED"
    _plant(d / "model.zip", marker)
    shutil.copy(d / "model.zip", d / "checkpoint.zip")  # the file name older opsrl loaded
    # Positive control: stable-baselines3's own loader runs the payload.
    shutil.copy(d / "model.zip", tmp_path / "control.zip")
    PPO.load(tmp_path / "control.zip", device="cpu")
    assert marker.exists()
    marker.unlink()

    p = _cli("evaluate", "--run", str(d), "--episodes", "2", "--ic", "demo")
    assert p.returncode == 0 and "ppo" in p.stdout, p.stderr
    assert main(["train", "--resume", str(d), "--timesteps", "1024", "--no-progress"]) == 0
    assert not marker.exists()
    # A payload in place of the checkpoint is refused as a damaged file, not run.
    shutil.copy(d / "model.zip", d / rundir.CHECKPOINT)
    assert main(["evaluate", "--run", str(d), "--episodes", "2"]) == 2
    assert "not a readable safetensors file" in capsys.readouterr().err
    assert not marker.exists()


# --- interruptions: real processes, real signals ---------------------------------------------


def _metrics_steps(run: Path) -> list[int]:
    return pd.read_csv(run / "metrics.csv")["time/total_timesteps"].astype(int).tolist()


def _checkpointed(run: Path, at_least: int) -> bool:
    st = rundir.read_status(run)
    return bool(st and st.get("checkpoint") and st["num_timesteps"] >= at_least)


def _assert_consistent(run: Path, total: int) -> None:
    m = pd.read_csv(run / "metrics.csv")
    assert m["time/total_timesteps"].tolist() == list(range(512, total + 1, 512))
    assert m["time/iterations"].tolist() == list(range(1, total // 512 + 1))
    assert m["time/time_elapsed"].is_monotonic_increasing


def test_sigterm_saves_a_checkpoint_refuses_a_second_writer_and_resumes(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("checkpoint_every: 1024\n")
    run = tmp_path / "run"
    p1 = _start("train", "--config", str(cfg), "--timesteps", "500000", "--out", str(run), *SMALL)
    try:
        _wait(lambda: _checkpointed(run, 1024), "the first checkpoint")
        # A second writer (this process: the lock is per open file, so it counts as one).
        assert main(["train", "--timesteps", "512", "--out", str(run), "--force", *SMALL]) == 2
        assert "another opsrl process" in capsys.readouterr().err
        assert p1.poll() is None, "the live run must survive a second --force"
        p1.send_signal(signal.SIGTERM)
        _, err = p1.communicate(timeout=60)
    finally:
        p1.kill()
    assert p1.returncode == 143, err
    assert "interrupted by SIGTERM: checkpoint of step" in err and "Traceback" not in err, err
    saved = rundir.load_checkpoint(run)[1]["num_timesteps"]
    assert f"checkpoint of step {saved:,} saved" in err
    assert rundir.read_status(run)["status"] == "interrupted"
    assert _metrics_steps(run) == list(range(512, saved + 1, 512))
    total = saved + 1024
    assert main(["train", "--resume", str(run), "--timesteps", str(total), "--no-progress"]) == 0
    _assert_consistent(run, total)


def test_sigkill_resumes_from_the_last_checkpoint_and_cuts_metrics(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("checkpoint_every: 2048\n")
    run = tmp_path / "run"
    p1 = _start("train", "--config", str(cfg), "--timesteps", "500000", "--out", str(run), *SMALL)

    def rows_after_checkpoint() -> bool:
        st = rundir.read_status(run)
        if not (st and st.get("checkpoint") and (run / "metrics.csv").exists()):
            return False
        try:
            steps = _metrics_steps(run)
        except (ValueError, KeyError):  # read while the writer rewrites the file
            return False
        return bool(steps) and steps[-1] > st["num_timesteps"]

    try:
        _wait(rows_after_checkpoint, "metrics rows after a checkpoint")
        p1.kill()
        p1.communicate(timeout=30)
    finally:
        p1.kill()
    saved = rundir.load_checkpoint(run)[1]["num_timesteps"]
    assert _metrics_steps(run)[-1] > saved  # stale rows that a resume must cut
    total = saved + 1024
    assert main(["train", "--resume", str(run), "--timesteps", str(total), "--no-progress"]) == 0
    assert f"resuming {run} at step {saved:,}" in capsys.readouterr().err
    _assert_consistent(run, total)


_READY = """
import sys
from opsrl.cli import main
print("ready", flush=True)
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(
    "sig,delay_s",
    [
        (signal.SIGINT, 0.0),
        pytest.param(signal.SIGINT, 0.5, marks=pytest.mark.slow),
        (signal.SIGTERM, 0.2),
    ],
)
def test_early_interrupt_is_a_message_that_does_not_lie(tmp_path, sig, delay_s):
    run = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-c", _READY, "train", "--timesteps", "4096", "--out", str(run), *SMALL],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        time.sleep(delay_s)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert "Traceback" not in err, err
    if p.returncode == 0:
        pytest.skip("training finished before the signal arrived")
    assert p.returncode == 128 + sig, err
    assert "interrupted" in err
    ckpt = rundir.load_checkpoint(run) if run.exists() else None
    if "checkpoint of step" in err:
        assert ckpt is not None and f"step {ckpt[1]['num_timesteps']:,} saved" in err
    else:
        assert ckpt is None
