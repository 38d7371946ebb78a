"""synth -> verify -> train -> evaluate through ``opsrl.cli.main``, with a shield file.

The file's shield (lambda = 0.5 on stationkeeping: 6 table entries differ from the default
lambda = 1 shield) must be the one training and evaluation run behind; files made for
another task or another abstraction are refused with exit 2 before anything is written.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from opsrl.cli import main
from opsrl.envs.shield_workflow import task_shield_from_file
from opsrl.envs.shielding import default_shield
from opsrl.shields.shieldfile import load_shield
from opsrl.tasks.base import ConfigError

HAS_STORM = importlib.util.find_spec("stormpy") is not None


def _spy(monkeypatch: pytest.MonkeyPatch, module: Any, name: str) -> list[Any]:
    """Record the ``shield`` each call of ``module.name`` runs behind."""
    seen: list[Any] = []
    real = getattr(module, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        out = real(*args, **kwargs)
        seen.append(kwargs.get("shield") if name == "evaluate" else out.core.shield)
        return out

    monkeypatch.setattr(module, name, wrapper)
    return seen


def test_synth_verify_train_evaluate_with_a_shield_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from opsrl.agents import evaluate as evaluate_mod
    from opsrl.agents import ppo

    sh, run = tmp_path / "sk.json", tmp_path / "run"
    synth = ["shield", "synth", "--task", "stationkeep", "--lambda", "0.5", "--out", str(sh)]
    assert main(synth) == 0
    if HAS_STORM:
        assert main(["shield", "verify", str(sh)]) == 0
        assert "verified" in capsys.readouterr().out
    file_shield, _ = load_shield(sh)
    default = default_shield("stationkeep")
    assert int(np.sum(file_shield.allowed != default.allowed)) == 6  # not the default shield

    trained = _spy(monkeypatch, ppo, "make_vec_env")
    argv = ["train", "--task", "stationkeep", "--shield-file", str(sh), "--timesteps", "2048",
            "--n-envs", "8", "--out", str(run), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["shield_file"] == str(sh.resolve()) and cfg["shield"] is True
    assert len(trained) == 1
    np.testing.assert_array_equal(trained[0].allowed, file_shield.allowed)
    np.testing.assert_array_equal(trained[0].strategy, file_shield.strategy)
    assert trained[0].lam == 0.5

    evaluated = _spy(monkeypatch, evaluate_mod, "evaluate")
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--run", str(run), "--episodes", "20", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert len(res["returns"]) == 20 and res["policy"].startswith("shielded ppo")
    np.testing.assert_array_equal(evaluated[-1].allowed, file_shield.allowed)

    # a baseline behind the file: the lambda = 1 file keeps random modes from failing
    # (stationkeeping: 0 shielded failures in 1,000 episodes, test_task_shields)
    strict = tmp_path / "strict.json"
    assert main(["shield", "synth", "--task", "stationkeep", "--out", str(strict)]) == 0
    argv = ["evaluate", "--policy", "random", "--task", "stationkeep", "--shield-file",
            str(strict), "--episodes", "100", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(out.read_text())["failure_rate"] == 0.0
    np.testing.assert_array_equal(evaluated[-1].allowed, default.allowed)


def test_prism_imported_and_spec_files_run_behind_the_task(tmp_path: Path) -> None:
    base = tmp_path / "leo"
    assert main(["shield", "synth", "--task", "leo", "--out", str(tmp_path / "a.json"),
                 "--prism", str(base)]) == 0  # fmt: skip
    imported = tmp_path / "imported.json"
    mdp = tmp_path / "leo.mdp.prism"
    assert main(["shield", "synth", "--from-prism", str(mdp), "--out", str(imported)]) == 0
    shield = task_shield_from_file(imported, "leo")
    ref = default_shield("leo")
    assert shield.abstraction == ref.abstraction  # the task's, since the file has none
    # re-solving the restricted MDP keeps exactly the default table where it is winning
    win = ref.value >= 1.0
    np.testing.assert_array_equal(shield.allowed[win], ref.allowed[win])
    spec = tmp_path / "spec.json"
    obligation = "G !fail & G (charge_low -> X !wheel_alert)"
    assert main(["shield", "synth", "--task", "leo", "--spec", obligation, "--out", str(spec)]) == 0
    runtime = task_shield_from_file(spec, "leo")
    assert runtime.allowed.shape == ref.allowed.shape  # the projected rows, one per state
    out = tmp_path / "e.json"
    argv = ["evaluate", "--policy", "random", "--task", "leo", "--shield-file", str(spec),
            "--episodes", "8", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def test_a_file_for_another_task_or_abstraction_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    leo = tmp_path / "leo.json"
    assert main(["shield", "synth", "--task", "leo", "--out", str(leo)]) == 0
    run = tmp_path / "run"
    train = ["train", "--task", "stationkeep", "--timesteps", "512", "--n-envs", "8",
             "--out", str(run), "--no-progress", "--shield-file"]  # fmt: skip
    err = _refused([*train, str(leo)], capsys)
    assert "was made for task 'leo', not 'stationkeep'" in err and str(leo) in err
    assert not run.exists()
    err = _refused(["evaluate", "--task", "stationkeep", "--shield-file", str(leo)], capsys)
    assert "was made for task 'leo'" in err

    sk = tmp_path / "sk.json"
    assert main(["shield", "synth", "--task", "stationkeep", "--out", str(sk)]) == 0
    doc = json.loads(sk.read_text())
    var = doc["variables"][0]
    old = var["thresholds"][0]
    var["thresholds"][0] = old * 2  # another abstraction: same labels and state names
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    err = _refused([*train, str(other)], capsys)
    assert f"variable {var['name']!r} has thresholds" in err and str(old * 2) in err
    assert not run.exists()
    with pytest.raises(ConfigError) as e:
        task_shield_from_file(other, "stationkeep")
    assert e.value.field == "shield_file"

    doc = json.loads(sk.read_text())
    doc["source"]["task"] = None  # provenance erased: the abstraction still decides
    doc["variables"][0]["key"] = "something_else"
    other.write_text(json.dumps(doc))
    err = _refused(["evaluate", "--task", "stationkeep", "--shield-file", str(other)], capsys)
    assert "has key 'something_else'" in err
    # lambda belongs to the file
    err = _refused([*train, str(sk), "--shield-lambda", "0.5"], capsys)
    assert "shield_lambda" in err and "own lambda" in err
