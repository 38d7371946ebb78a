"""Robustness study (Table 5, Figs. 12-13) at a CI size, on agents that need no training."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from opsrl.errors import ConfigError
from opsrl.results.studies import RobustnessResult
from opsrl.studies.robustness import (
    EVAL_SEED,
    PRESETS,
    Preset,
    basilisk_points,
    grid,
    robustness,
    signed,
)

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
    sci = res.agents["shielded always-science"]
    by = {(p["j2_scale"], p["q_scale"]): p for p in sci.points}
    # the default shield assumes nominal drift: at 100x J2 always-science behind it fails
    # from the demonstration IC (the colleague's measurement: ~98 % of episodes)
    assert by[100.0, 0.1]["failure_rate"] > 0.5
    assert by[0.1, 0.1]["failure_rate"] == 0.0
    assert sci.share_failing_points >= 0.25
    for agent, d in res.agents.items():
        m = np.array(d.gp["mean"])
        assert m.shape == (41, 41)
        nom = d.nominal_reward
        np.testing.assert_allclose(d.share_keep90, np.mean(m >= nom - 0.1 * abs(nom)))
        # the GP mean passes near the measured means at the sampled corners
        corner = {(0, 0): (0.1, 0.1), (-1, -1): (100.0, 100.0)}
        pts = {(p["j2_scale"], p["q_scale"]): p["mean"] for p in d.points}
        for (i, j), key in corner.items():
            assert abs(m[i, j] - pts[key]) < 0.15 + 0.2 * abs(pts[key]), (agent, key)
    saved = json.loads((out / "results.json").read_text())
    assert saved["agents"].keys() == res.agents.keys()
    assert saved == res.to_json() and RobustnessResult.from_json(saved) == res
    assert (out / "fig12.png").stat().st_size > 1000
    assert "heuristic" in (out / "table5.md").read_text()


@pytest.mark.slow  # the default run keeps the report test's robustness study with its Basilisk grid
def test_leo_basilisk_grid_reports_the_backend_difference(tmp_path: Path) -> None:
    """Each Basilisk point's numbers are the two backends' own evaluations, and their gap."""
    pytest.importorskip("Basilisk")
    from opsrl.agents.evaluate import evaluate
    from opsrl.agents.policy import baseline_policy

    specs = {
        "heuristic": {"kind": "baseline", "arg": "heuristic", "shield": False},
        "always-science": {"kind": "baseline", "arg": "always-science", "shield": False},
    }
    fixed = {"n_decisions": 6}  # short episodes: Basilisk runs ~70 decisions/s
    out = tmp_path / "rob"
    res = robustness("leo", Preset(points=2, samples=2, basilisk_grid="corners"), out,
                     specs=specs, task_params=fixed, workers=2, progress=False)  # fmt: skip
    bsk = res.basilisk
    assert bsk is not None and bsk.grid == "corners" and bsk.samples == 1
    assert [(r.params["mass_kg"], r.params["load_w"]) for r in bsk.points] == [
        (330.0, 5.0), (200.0, 3.0), (200.0, 7.0), (400.0, 3.0), (400.0, 7.0)]  # fmt: skip
    for r in bsk.points[::4]:  # nominal and (400 kg, 7 W), recomputed here
        params = {**fixed, "mass_kg": r.params["mass_kg"], "load_w": r.params["load_w"]}
        for agent, c in r.agents.items():
            pol = baseline_policy(specs[agent]["arg"], 3, 0, task="leo", obs_model="ldr")
            got = {b: evaluate(pol, "leo", episodes=1, ic="demo", seed=EVAL_SEED, backend=b,
                               task_params=params).mean
                   for b in ("surrogate", "basilisk")}  # fmt: skip
            assert c.surrogate == pytest.approx(got["surrogate"], abs=1e-12)
            assert c.basilisk == pytest.approx(got["basilisk"], abs=1e-12)
            assert c.diff == pytest.approx(c.basilisk - c.surrogate, abs=1e-15)
            # reward is per decision / n_decisions (max 1); over 6 decisions the backends agree
            assert abs(c.diff) < 2e-3 and 0.0 < c.surrogate <= 1.0
    for agent, d in bsk.agents.items():
        diffs = [abs(r.agents[agent].diff) for r in bsk.points]
        assert d.max_abs_diff == pytest.approx(max(diffs))
        assert d.mean_abs_diff == pytest.approx(np.mean(diffs))
    saved = json.loads((out / "results.json").read_text())
    assert saved["basilisk"]["points"] == [p.to_json() for p in bsk.points]
    assert saved["task_params"] == fixed and RobustnessResult.from_json(saved) == res
    assert (out / "fig12_basilisk.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (out / "table5.md").read_text()
    c = bsk.points[0].agents["heuristic"]
    assert f"{c.surrogate:.4f} / {c.basilisk:.4f} ({signed(c.diff)})" in table
    # a rerun finds every job done (the Basilisk jobs included): same numbers, nothing rerun
    again = robustness("leo", Preset(points=2, samples=2, basilisk_grid="corners"), out,
                       specs=specs, task_params=fixed, workers=2, progress=False)  # fmt: skip
    assert again.basilisk is not None and again.basilisk.points == bsk.points


def test_signed_differences_have_no_negative_zero() -> None:
    assert [signed(x) for x in (-1e-9, 4.9e-5, 0.0019, -0.00186)] == [
        "0.0000", "0.0000", "+0.0019", "-0.0019"]  # fmt: skip


def test_basilisk_grid_needs_a_basilisk_task(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no Basilisk backend"):
        robustness("stationkeep", "quick", tmp_path, specs=SPECS, basilisk_grid="coarse")
    with pytest.raises(ConfigError, match="choose one of"):
        robustness("leo", "quick", tmp_path, specs=SPECS, basilisk_grid="fine")
    assert basilisk_points("leo", "none") == ()
    coarse = basilisk_points("leo", "coarse")
    assert {(p["mass_kg"], p["load_w"]) for p in coarse} == {
        (m, w) for m in (200.0, 300.0, 400.0) for w in (3.0, 5.0, 7.0)}  # fmt: skip
    assert PRESETS["paper"].basilisk_grid == "coarse" and PRESETS["quick"].basilisk_grid is None


def test_cli_basilisk_grid_on_stationkeeping_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from opsrl.cli import main

    argv = ["study", "robustness", "--task", "stationkeep", "--basilisk-grid", "coarse",
            "--out", str(tmp_path / "r"), "--no-progress"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr()
    assert "basilisk_grid" in err.err + err.out and "no Basilisk backend" in err.err + err.out
    assert not (tmp_path / "r" / "agents").exists()  # refused before training anything


def test_recorded_basilisk_table_is_consistent() -> None:
    """The measured surrogate-vs-Basilisk table (``bench/results/basilisk_robustness.json``,
    which the docs' Studies page renders): each difference is its two rewards' and the stated
    bound is the table's largest difference."""
    import json
    import re
    import sys

    root = Path(__file__).parents[2]
    sys.path.insert(0, str(root / "docs"))
    try:
        import hooks  # the docs' renderer of the table: the cells checked are the page's
    finally:
        sys.path.remove(str(root / "docs"))
    doc = json.loads((root / "bench" / "results" / "basilisk_robustness.json").read_text())
    table = hooks.basilisk_robustness_table()
    cells = re.findall(r"(-?\d\.\d{4}) / (-?\d\.\d{4}) \((0\.0000|[+-]\d\.\d{4})\)", table)
    assert len(cells) == 9 * 4
    points = {(m, w) for m, w in re.findall(r"^\| (\d+) \| (\d) \|", table, re.M)}
    assert points == {(str(m), str(w)) for m in (200, 300, 400) for w in (3, 5, 7)}
    diffs = []
    for s, b, d in cells:
        assert abs(float(b) - float(s) - float(d)) <= 1.01e-4, (s, b, d)
        diffs.append(abs(float(d)))
    bound = re.search(r"(\d\.\d{4})", hooks.render("basilisk_robustness_bound", None))
    assert bound is not None and float(bound.group(1)) == max(diffs)
    assert doc["stated_bound"] == max(diffs)
