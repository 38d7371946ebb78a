"""One trainer interface: every tool takes every run; one results.json layout, old ones read.

``old_runs/`` holds run directories written by opsrl before opsrl-results/2 (``opsrl train``
of the previous commit, stationkeeping, tiny budgets): ``sb3`` (shielded, one seed),
``jax`` (one seed), ``jaxm`` (shielded, seeds 0-1: ``seed_<s>/``) and ``jaxg`` (seeds 0-1 x
``ent_coef=0,0.1``: ``member_<k>/``). Their policies are tensors (never pickles) and their
``results.json`` the two old layouts, which :func:`opsrl.agents.rundir.read_results` converts.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from opsrl.agents import rundir, trainers
from opsrl.cli import main
from opsrl.config import TrainConfig
from opsrl.errors import ConfigError

OLD = Path(__file__).parent / "old_runs"
SMALL = {"task": "stationkeep", "timesteps": 1024, "n_envs": 8, "n_steps": 64,
         "checkpoint_every": 0}  # fmt: skip


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Run (or member) directories: trainer x single/member x shielded/not."""
    home = tmp_path_factory.mktemp("runs")
    for name in ("sb3", "jax", "jaxm", "jaxg"):
        shutil.copytree(OLD / name, home / name)
    trainers.train(TrainConfig(**SMALL), home / "sb3_plain", progress=False)
    trainers.train(TrainConfig(**SMALL, shield=True), home / "sb3m", seeds=[0, 2],
                   progress=False)  # fmt: skip
    return {
        "sb3-single-shielded": home / "sb3",
        "sb3-single-plain": home / "sb3_plain",
        "sb3-member-shielded": home / "sb3m" / "seed_2",
        "jax-single-plain": home / "jax",
        "jax-member-shielded": home / "jaxm" / "seed_1",
        "jax-member-plain": home / "jaxg" / "member_3",
    }


KINDS = ["sb3-single-shielded", "sb3-single-plain", "sb3-member-shielded", "jax-single-plain",
         "jax-member-shielded", "jax-member-plain"]  # fmt: skip


@pytest.mark.parametrize("kind", KINDS)
def test_load_run_gives_config_policy_and_shield(runs: dict[str, Path], kind: str) -> None:
    run = trainers.load_run(runs[kind])
    assert run.cfg.trainer == kind.split("-")[0] and run.run_dir == runs[kind]
    assert (run.shield is not None) == kind.endswith("shielded") == run.cfg.shield
    obs = np.zeros((5, 4), np.float32)
    modes = run.policy.act(obs, np.zeros(5, np.int64))
    assert modes.shape == (5,) and set(modes.tolist()) <= {0, 1, 2}
    layers, act = run.network()
    assert act == "tanh" and [w.shape for w, _ in layers] == [(64, 4), (64, 64), (3, 64)]
    # the exported network is the policy: its argmax on random observations is the action
    x = np.random.default_rng(0).normal(size=(64, 4)).astype(np.float32)
    h = x
    for w, b in layers[:-1]:
        h = np.tanh(h @ w.T + b)
    w, b = layers[-1]
    expected = np.argmax(h @ w.T + b, axis=1)
    np.testing.assert_array_equal(run.policy.act(x, np.zeros(64, np.int64)), expected)


@pytest.mark.parametrize("kind", KINDS)
def test_evaluate_plan_export_take_every_run(
    runs: dict[str, Path], kind: str, tmp_path: Path
) -> None:
    run = runs[kind]
    res_json = tmp_path / "eval.json"
    argv = ["evaluate", "--run", str(run), "--episodes", "2", "--json", str(res_json)]
    assert main(argv) == 0
    ev = json.loads(res_json.read_text())
    assert len(ev["returns"]) == 2 and ev["task"] == "stationkeep"
    assert main(["plan", "--run", str(run), "--horizon", "4", "--out", str(tmp_path / "p")]) == 0
    proc = json.loads((tmp_path / "p" / "procedure.json").read_text())
    assert len(proc["decisions"]) == 4 and proc["policy"]["source"] == str(run)
    shield = "default" if kind.endswith("shielded") else "none"
    assert proc["policy"]["shield"]["kind"] == shield  # behind the shield it trained behind
    assert main(["export", "--run", str(run), "--out", str(tmp_path / "policy.npz")]) == 0
    with np.load(tmp_path / "policy.npz") as z:
        assert str(z["meta_trainer"]) == f"{kind.split('-')[0]}-ppo"


def test_a_multi_member_run_names_its_members(runs: dict[str, Path]) -> None:
    for top in (runs["sb3-member-shielded"].parent, runs["jax-member-plain"].parent):
        with pytest.raises(ConfigError, match=r"policies \(one per seed or grid member\)"):
            trainers.load_run(top)


def test_old_results_layouts_are_read_with_their_numbers() -> None:
    old = json.loads((OLD / "sb3" / "results.json").read_text())
    new = rundir.read_results(OLD / "sb3")
    assert new is not None and new["schema"] == rundir.RESULTS_SCHEMA and new["trainer"] == "sb3"
    (m,) = new["members"]
    assert m["final_train_reward"] == old["recent_mean_reward"]
    assert m["failure_rate"] == old["recent_failure_rate"]
    assert m["episodes"] == old["recent_episodes"] and m["policy"] == rundir.CHECKPOINT
    old = json.loads((OLD / "jaxg" / "results.json").read_text())
    new = rundir.read_results(OLD / "jaxg")
    assert new is not None and new["grid"] == old["grid"]
    assert [(m["dir"], m["seed"], m["settings"], m["final_train_reward"]) for m in new["members"]] \
        == [(m["dir"], m["seed"], m["settings"], m["train_ep_return_last10"])
            for m in old["per_seed"]]  # fmt: skip
    assert new["members"][3]["policy"] == "member_3/policy.safetensors"
    own = rundir.read_results(OLD / "jaxg" / "member_3")
    assert own is not None and own["members"][0]["final_train_reward"] == 0.17619609832763672


def test_a_results_file_opsrl_cannot_read_is_one_message(tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(OLD / "jax", run)
    (run / "results.json").write_text(json.dumps({"what": "else"}))
    with pytest.raises(ConfigError, match=r"results.json.*not a results document"):
        trainers.load_run(run)
    doc = rundir.read_results(OLD / "jax")
    assert doc is not None
    doc["members"][0]["failure_rate"] = 2.0
    (run / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"members/0/failure_rate"):
        trainers.load_run(run)
    with pytest.raises(ConfigError, match="results"):
        rundir.write_results(run, doc)  # the writer validates too


def test_results_schema_is_package_data_and_valid() -> None:
    import jsonschema

    schema = rundir.results_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert "agents/results.schema.json" in Path("pyproject.toml").read_text()


def test_new_runs_write_the_one_layout(runs: dict[str, Path]) -> None:
    top = runs["sb3-member-shielded"].parent
    doc = json.loads((top / "results.json").read_text())
    assert doc["schema"] == "opsrl-results/2" and [m["seed"] for m in doc["members"]] == [0, 2]
    for m in doc["members"]:
        own = json.loads((top / m["dir"] / "results.json").read_text())["members"][0]
        assert own["final_train_reward"] == m["final_train_reward"]
        assert (top / m["policy"]).is_file()


def test_registry_and_refusals(tmp_path: Path) -> None:
    assert {"sb3", "jax"} <= set(trainers.trainer_names())
    with pytest.raises(ConfigError, match=r"trainer.*known trainers"):
        trainers.get_trainer("nope")
    with pytest.raises(ConfigError, match=r"trainer.*known trainers"):
        TrainConfig(trainer="nope")
    from opsrl.agents import ppo

    with pytest.raises(ConfigError, match=r"trainer='jax'"):
        ppo.train(TrainConfig(**SMALL, trainer="jax"), tmp_path / "r")  # no silent sb3 run

    class Fake:
        name = "fake"

        def check(self, cfg): ...
        def train(self, cfg, out, **kw):
            return {"trained": str(out)}

        def resume(self, run_dir, timesteps=None, **kw): ...
        def load(self, run_dir): ...
        def network(self, run): ...

    trainers.register_trainer("fake", Fake)
    try:
        assert trainers.train(TrainConfig(trainer="fake"), tmp_path / "f") == {
            "trained": str(tmp_path / "f")}  # fmt: skip
        assert isinstance(trainers.get_trainer("fake"), trainers.Trainer)
    finally:
        trainers.unregister_trainer("fake")
    with pytest.raises(ConfigError, match=r"trainer.*known trainers"):
        TrainConfig(trainer="fake")


def test_loading_and_resuming_a_jax_run_imports_no_torch(tmp_path: Path) -> None:
    code = (
        "import sys; from opsrl.agents import trainers; "
        f"r = trainers.load_run({str(OLD / 'jaxm' / 'seed_0')!r}); "
        "import opsrl.agents.jax_ppo, opsrl.agents.rundir; "
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def tb_scalars(tb_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """The scalars of the TensorBoard event files under ``tb_dir`` (tensorboard's reader)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_dir))
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def test_tensorboard_events_are_the_metrics(tmp_path: Path) -> None:
    metrics = {"ep_return_mean": np.array([np.nan, 0.25, 0.5]), "episodes": np.array([0, 3, 4])}
    rundir.write_tensorboard(tmp_path / "tb", metrics, 128)
    rundir.write_tensorboard(tmp_path / "tb", metrics, 128)  # rewritten, not appended
    got = tb_scalars(tmp_path / "tb")
    assert got["train/ep_return_mean"] == [(256, 0.25), (384, 0.5)]  # NaN rows left out
    assert got["train/episodes"] == [(128, 0.0), (256, 3.0), (384, 4.0)]
    assert len(list((tmp_path / "tb").iterdir())) == 1


def test_sb3_members_resume_one_after_another(tmp_path: Path) -> None:
    out = tmp_path / "m"
    first = trainers.train(TrainConfig(**{**SMALL, "timesteps": 512}), out, seeds=[1, 0],
                           progress=False)  # fmt: skip
    assert [m["dir"] for m in first["members"]] == ["seed_1", "seed_0"]
    assert rundir.read_status(out)["status"] == "done"  # type: ignore[index]
    again = trainers.resume(out, 1024, progress=False)
    assert [m["seed"] for m in again["members"]] == [1, 0]
    assert again["num_timesteps"] == 1024
    for m in again["members"]:
        assert rundir.read_status(out / m["dir"])["num_timesteps"] == 1024  # type: ignore[index]
    assert trainers.load_run(out / "seed_0").cfg.timesteps == 1024  # recorded in config.yaml


@pytest.mark.slow  # ~90 s (two subprocesses compile the shielded program); the default run keeps
# test_loading_and_resuming_a_jax_run_imports_no_torch, the same promise without a shield
def test_training_and_resuming_a_shielded_jax_run_import_no_torch(tmp_path: Path) -> None:
    """``opsrl train --trainer jax`` and ``--resume`` of it: neither torch nor stable-baselines3."""
    out = tmp_path / "run"
    cfg, run = str(tmp_path / "c.yaml"), str(out)
    code = (
        "import sys; from opsrl.cli import main; "
        f"a = ['--task', 'stationkeep', '--config', {cfg!r}, '--no-progress']; "
        f"assert main(['train', '--trainer', 'jax', '--shield', '--out', {run!r}, *a]) == 0; "
        f"assert main(['train', '--resume', {run!r}, '--timesteps', '256', '--no-progress']) == 0; "
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )  # fmt: skip
    (tmp_path / "c.yaml").write_text("timesteps: 128\nn_envs: 2\nn_steps: 64\nn_minibatches: 2\n"
                                     "n_epochs: 1\ncheckpoint_every: 0\n")  # fmt: skip
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split()[-2:] == ["False", "False"]
    doc = rundir.read_results(out)
    assert doc is not None and doc["num_timesteps"] == 256 and doc["trainer"] == "jax"
