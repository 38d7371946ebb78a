"""The file formats' JSON Schemas (docs: Reference, File formats) hold for files opsrl writes.

``status.json`` (``opsrl-run/1``) and ``results.json`` (``opsrl-results/2``) of run directories
written by both trainers just now, the marker of the stored runs of ``tests/agents/old_runs``,
and the GA's ``timeline.json`` (``opsrl-timeline/1``); each schema also rejects a damaged file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from opsrl.agents import trainers
from opsrl.agents.timeline_ga import GAConfig, run_ga
from opsrl.config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
AGENTS = ROOT / "src" / "opsrl" / "agents"
SMALL = {"task": "stationkeep", "timesteps": 1024, "n_envs": 8, "n_steps": 64,
         "checkpoint_every": 0}  # fmt: skip


def schema(name: str) -> dict[str, Any]:
    doc = json.loads((AGENTS / name).read_text())
    jsonschema.Draft202012Validator.check_schema(doc)
    return doc


def _train(trainer: str, out: Path) -> Path:
    seeds = [0, 1] if trainer == "jax" else None
    trainers.train(TrainConfig(**SMALL, trainer=trainer), out, seeds=seeds, progress=False)
    return out


@pytest.fixture(scope="module")
def sb3_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished stable-baselines3 run (tiny budget)."""
    return _train("sb3", tmp_path_factory.mktemp("formats") / "sb3")


# the jax run compiles its program (~10 s): slow, so the default run keeps the sb3 case
@pytest.mark.parametrize("trainer", ["sb3", pytest.param("jax", marks=pytest.mark.slow)])
def test_status_and_results_of_a_new_run_follow_their_schemas(
    sb3_run: Path, tmp_path: Path, trainer: str
) -> None:
    run = sb3_run if trainer == "sb3" else _train("jax", tmp_path / "jax")
    status = json.loads((run / "status.json").read_text())
    jsonschema.validate(status, schema("status.schema.json"))
    assert status["status"] == "done" and status["num_timesteps"] >= SMALL["timesteps"]
    results = json.loads((run / "results.json").read_text())
    jsonschema.validate(results, schema("results.schema.json"))
    assert results["trainer"] == trainer
    assert len(results["members"]) == (2 if trainer == "jax" else 1)


def test_the_stored_runs_markers_follow_the_schema() -> None:
    found = sorted((ROOT / "tests" / "agents" / "old_runs").rglob("status.json"))
    assert len(found) >= 4
    for path in found:
        jsonschema.validate(json.loads(path.read_text()), schema("status.schema.json"))


def test_status_schema_rejects_what_is_no_marker(sb3_run: Path) -> None:
    status = json.loads((sb3_run / "status.json").read_text())
    unmarked = {k: v for k, v in status.items() if k != "schema"}
    bad_ones = [{**status, "status": "finished"}, {**status, "num_timesteps": -1}, unmarked,
                {**status, "extra": 1}]  # fmt: skip
    for bad in bad_ones:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema("status.schema.json"))


def test_the_ga_timeline_follows_its_schema(tmp_path: Path) -> None:
    cfg = GAConfig(task="stationkeep", population=4, generations=1, noise_seeds=1, seed=0)
    policy = run_ga(cfg, tmp_path)
    doc = json.loads((tmp_path / "timeline.json").read_text())
    jsonschema.validate(doc, schema("timeline.schema.json"))
    assert doc["modes"] == policy.modes.tolist() and doc["task"] == "stationkeep"
    assert len(doc["history"]) == 2  # generation 0 and 1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**doc, "modes": [0, -1]}, schema("timeline.schema.json"))
