"""Robust shield inputs, the od_timer abstraction, and --param on the CLI."""

from __future__ import annotations

import pytest

from opsrl.cli import main
from opsrl.envs.shield_workflow import parse_robust, robust_points, variant_model
from opsrl.envs.shielding import default_shield
from opsrl.errors import ConfigError


def test_parse_robust_and_points_include_corners() -> None:
    r = parse_robust("j2_scale=0.1:100,q_scale=0.1:100", "stationkeep")
    assert r == {"j2_scale": (0.1, 100.0), "q_scale": (0.1, 100.0)}
    pts = robust_points(r)
    assert len(pts) == 9
    for corner in ((0.1, 0.1), (0.1, 100.0), (100.0, 0.1), (100.0, 100.0)):
        assert any(abs(p["j2_scale"] - corner[0]) < 1e-9 and abs(p["q_scale"] - corner[1])
                   < 1e-9 for p in pts)  # fmt: skip
    assert sorted({round(p["j2_scale"], 6) for p in pts}) == [0.1, 3.162278, 100.0]
    assert {p["mass_kg"] for p in robust_points({"mass_kg": (200.0, 400.0)})} == {
        200.0, 300.0, 400.0}  # fmt: skip
    for bad in ("j2_scale=0.1", "nope=1:2", "j2_scale=5:1", "j2_scale=-1:2"):
        with pytest.raises(ConfigError):
            parse_robust(bad, "stationkeep")


def test_od_timer_is_an_option_and_the_default_is_unchanged() -> None:
    m = variant_model("stationkeep", "od_timer")
    assert m.abstraction.n_states == 2 * 5 + 1  # (nominal, high) x 5 cov labels + fail
    assert (
        variant_model("stationkeep", None).abstraction == default_shield("stationkeep").abstraction
    )
    with pytest.raises(ConfigError):
        variant_model("stationkeep", "nope")


def test_evaluate_param_override(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--policy", "always-science", "--episodes", "3", "--ic", "demo",
                 "--param", "j2_scale=100", "--shield"]) == 0  # fmt: skip
    assert "100%" in capsys.readouterr().out  # fails at 100x J2 behind the nominal shield
    assert main(["evaluate", "--policy", "random", "--episodes", "1", "--param", "j2=x"]) == 2
