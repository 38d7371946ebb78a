"""The studies' typed results read what the studies write, old files included, and write it back."""

from __future__ import annotations

import json
from typing import Any

import pytest

from opsrl.errors import ConfigError
from opsrl.results.studies import (
    IntrinsicDimResult,
    RobustnessResult,
    SensitivityResult,
    read_study,
)

SENS: dict[str, Any] = {
    "schema": "opsrl-sensitivity/1", "task": "stationkeep", "preset": "custom",
    "preset_values": {"timesteps": 768, "seeds": 2, "episodes": 5,
                      "grid": [["gamma", [0.9, 0.99]], ["n_steps", [32, 64]]]},
    "trainer": "jax", "eval_seed": 1000,
    "hyperparameters": {
        "gamma": {"values": [{"value": 0.9, "mean": 0.25, "std": 0.01, "n": 2},
                             {"value": 0.99, "mean": 0.3, "std": 0.02, "n": 2}],
                  "fit": {"slope": 0.5555555555555556, "intercept": -0.25, "r2": 0.9}},
        "n_steps": {"values": [{"value": 32, "mean": 0.2, "std": 0.0, "n": 1}],
                    "fit": {"slope": None, "intercept": None, "r2": None}},
    },
    "jobs": 6, "finished": 5, "failed": ["0123456789abcdef"],
    "job_wall_s": {"mean": 3.5, "sum": 17.5},
}  # fmt: skip

ROB: dict[str, Any] = {
    "schema": "opsrl-robustness/1", "task": "leo", "preset": "custom",
    "preset_values": {"points": 2, "samples": 1, "basilisk_grid": None},
    "agents": {"heuristic": {
        "nominal_reward": 0.9, "share_keep90": 0.75, "share_failing_points": 0.0,
        "failure_rate": 0.0,
        "gp": {"axes": [[200.0, 400.0], [3.0, 7.0]], "mean": [[0.9, 0.8], [0.85, 0.7]],
               "nominal": 0.9, "kernel": "1**2 * RBF(length_scale=0.3)"},
        "points": [{"mass_kg": 200.0, "load_w": 3.0, "mean": 0.91, "failure_rate": 0.0}]}},
    "job_wall_s": {"mean": 1.0, "sum": 4.0},
    "task_params": {"n_decisions": 6},
    "basilisk": {
        "grid": "corners", "samples": 1,
        "points": [{"mass_kg": 330.0, "load_w": 5.0, "agents": {"heuristic": {
            "surrogate": 0.9, "basilisk": 0.9012, "diff": 0.0012,
            "surrogate_failure_rate": 0.0, "basilisk_failure_rate": 0.0,
            "basilisk_wall_s": 7.5}}}],
        "agents": {"heuristic": {"mean_abs_diff": 0.0012, "max_abs_diff": 0.0012,
                                 "worst_point": {"mass_kg": 330.0, "load_w": 5.0}}},
        "job_wall_s": {"mean": 7.5, "sum": 7.5},
    },
}  # fmt: skip

IDIM: dict[str, Any] = {
    "schema": "opsrl-intrinsic-dim/1", "task": "stationkeep", "trainer": "jax",
    "projection": "auto", "eval_seed": 1000,
    "preset_values": {"dims": [5, 2000], "timesteps": 1536, "seeds": 2, "episodes": 5},
    "obs_models": {"ldr": {
        "D": 4739, "baseline": {"mean": 0.29, "std": 0.01},
        "curve": [{"d": 5, "mean": 0.1, "std": 0.05}, {"d": 2000, "mean": 0.28, "std": 0.0}],
        "d_int90": 2000,
        "per_seed": {"None": [{"seed": 0, "mean": 0.28, "std": 0.1, "failure_rate": 0.0}]},
        "projections": {"5": "dense", "2000": "fastfood"}}},
    "paper_table6": {"stationkeep ldr (simple obs)": "2,000"},
}  # fmt: skip


@pytest.mark.parametrize("doc", [SENS, ROB, IDIM], ids=["sensitivity", "robustness", "idim"])
def test_round_trip_is_the_same_document(doc: dict[str, Any]) -> None:
    r = read_study(json.loads(json.dumps(doc)))
    assert json.dumps(r.to_json()) == json.dumps(doc)  # same keys in the same order
    assert type(r).from_json(r.to_json()) == r


def test_files_from_before_the_jax_trainer_stay_as_they_were() -> None:
    """No ``trainer`` / ``projection`` / ``projections`` keys, no Basilisk, no task_params."""
    sens = {k: v for k, v in SENS.items() if k != "trainer"}
    idim = {k: v for k, v in IDIM.items() if k not in ("trainer", "projection")}
    idim["obs_models"] = {"ldr": {k: v for k, v in IDIM["obs_models"]["ldr"].items()
                                  if k != "projections"}}  # fmt: skip
    rob = {k: v for k, v in ROB.items() if k not in ("task_params", "basilisk")}
    for doc in (sens, idim, rob):
        r = read_study(doc)
        assert r.to_json() == doc
    s = SensitivityResult.from_json(sens)
    assert s.trainer is None and s.job_wall_s is not None and s.job_wall_s.sum == 17.5
    i = IntrinsicDimResult.from_json(idim)
    assert i.trainer is None and i.obs_models["ldr"].projections is None
    assert RobustnessResult.from_json(rob).basilisk is None


def test_read_by_attribute() -> None:
    s = SensitivityResult.from_json(SENS)
    g = s.hyperparameters["gamma"]
    assert [v.value for v in g.values] == [0.9, 0.99] and g.fit.slope == pytest.approx(5 / 9)
    assert isinstance(s.hyperparameters["n_steps"].values[0].value, int)  # 32, not 32.0
    r = RobustnessResult.from_json(ROB)
    assert r.basilisk is not None and r.basilisk.param_names == ["mass_kg", "load_w"]
    cell = r.basilisk.points[0].agents["heuristic"]
    assert cell.diff == 0.0012 and not cell.failed
    i = IntrinsicDimResult.from_json(IDIM)
    ldr = i.obs_models["ldr"]
    assert ldr.largest_d == 2000 and ldr.d_int90 == 2000 and i.preset is None


def test_what_is_no_study_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="not an opsrl study result"):
        read_study({"schema": "opsrl-compare/1"})
    with pytest.raises(ConfigError, match="hyperparameters"):
        read_study({"schema": "opsrl-sensitivity/1", "task": "leo"})
