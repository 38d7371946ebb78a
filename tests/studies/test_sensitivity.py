"""Sensitivity study (Table 3, Fig. 10) at a CI size: grid, per-value statistics, fits, resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from opsrl.studies.sensitivity import Preset, jobs_for, sensitivity


def test_tiny_sensitivity_study(tmp_path: Path) -> None:
    pr = Preset(timesteps=24 * 32, seeds=2, episodes=10, grid=(("gamma", (0.9, 0.99)),))
    out = tmp_path / "sens"
    res = sensitivity("stationkeep", pr, out, workers=2, progress=False)
    assert res["finished"] == 4 and not res["failed"]
    rows = jobs_for("stationkeep", pr, out)
    # per value: mean and 1 sigma over the seeds' evaluated rewards, read back from job files
    by_value: dict[float, list[float]] = {}
    for _, v, job in rows:
        rec = json.loads((out / "jobs" / f"{job.id}.json").read_text())
        assert rec["config"]["train"]["gamma"] == v
        by_value.setdefault(v, []).append(rec["result"]["mean"])
    per = res["hyperparameters"]["gamma"]["values"]
    for p in per:
        np.testing.assert_allclose(p["mean"], np.mean(by_value[p["value"]]))
        np.testing.assert_allclose(p["std"], np.std(by_value[p["value"]]))
    # the linear fit, independently: numpy's least squares through all (value, reward) points
    xs = [v for v, ys in by_value.items() for _ in ys]
    ys = [y for ys in by_value.values() for y in ys]
    slope, icpt = np.polyfit(xs, ys, 1)
    fit = res["hyperparameters"]["gamma"]["fit"]
    np.testing.assert_allclose([fit["slope"], fit["intercept"]], [slope, icpt], atol=1e-9)
    r = np.corrcoef(xs, ys)[0, 1]
    np.testing.assert_allclose(fit["r2"], r**2, atol=1e-9)
    assert (out / "fig10.png").stat().st_size > 1000
    assert "gamma" in (out / "table3.md").read_text()
    # resume: nothing runs again
    res2 = sensitivity("stationkeep", pr, out, workers=2, progress=False)
    assert res2["hyperparameters"] == res["hyperparameters"]
