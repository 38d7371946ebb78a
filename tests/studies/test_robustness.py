"""Robustness study (Table 5, Figs. 12-13) at a CI size, on agents that need no training."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from opsrl.studies.robustness import Preset, grid, robustness

SPECS = {
    "heuristic": {"kind": "baseline", "arg": "heuristic", "shield": False},
    "shielded always-science": {"kind": "baseline", "arg": "always-science", "shield": True},
}


def test_grid_is_table5() -> None:
    g = grid("stationkeep", 4)
    assert len(g) == 16 and {p["j2_scale"] for p in g} == {0.1, 1.0, 10.0, 100.0}
    leo = grid("leo", 3)
    assert {p["mass_kg"] for p in leo} == {200.0, 300.0, 400.0}
    assert {p["load_w"] for p in leo} == {3.0, 5.0, 7.0}


def test_tiny_robustness_study(tmp_path: Path) -> None:
    out = tmp_path / "rob"
    res = robustness("stationkeep", Preset(points=2, samples=3), out, specs=SPECS, workers=2,
                     progress=False)  # fmt: skip
    sci = res["agents"]["shielded always-science"]
    by = {(p["j2_scale"], p["q_scale"]): p for p in sci["points"]}
    # the default shield assumes nominal drift: at 100x J2 always-science behind it fails
    # from the demonstration IC (the colleague's measurement: ~98 % of episodes)
    assert by[100.0, 0.1]["failure_rate"] > 0.5
    assert by[0.1, 0.1]["failure_rate"] == 0.0
    assert sci["share_failing_points"] >= 0.25
    for agent, d in res["agents"].items():
        m = np.array(d["gp"]["mean"])
        assert m.shape == (41, 41)
        nom = d["nominal_reward"]
        np.testing.assert_allclose(d["share_keep90"], np.mean(m >= nom - 0.1 * abs(nom)))
        # the GP mean passes near the measured means at the sampled corners
        corner = {(0, 0): (0.1, 0.1), (-1, -1): (100.0, 100.0)}
        pts = {(p["j2_scale"], p["q_scale"]): p["mean"] for p in d["points"]}
        for (i, j), key in corner.items():
            assert abs(m[i, j] - pts[key]) < 0.15 + 0.2 * abs(pts[key]), (agent, key)
    saved = json.loads((out / "results.json").read_text())
    assert saved["agents"].keys() == res["agents"].keys()
    assert (out / "fig12.png").stat().st_size > 1000
    assert "heuristic" in (out / "table5.md").read_text()
