"""Sensitivity study (Table 3, Fig. 10) at a CI size: grid, per-value statistics, fits, resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from opsrl.results.studies import SensitivityResult
from opsrl.studies.sensitivity import Preset, jobs_for, sensitivity


def test_tiny_sensitivity_study(tmp_path: Path) -> None:
    pr = Preset(timesteps=24 * 32, seeds=2, episodes=10, grid=(("gamma", (0.9, 0.99)),))
    out = tmp_path / "sens"
    res = sensitivity("stationkeep", pr, out, workers=2, progress=False, trainer="sb3")
    assert res.finished == 4 and not res.failed
    rows = jobs_for("stationkeep", pr, out)
    # per value: mean and 1 sigma over the seeds' evaluated rewards, read back from job files
    by_value: dict[float, list[float]] = {}
    for _, v, job in rows:
        rec = json.loads((out / "jobs" / f"{job.id}.json").read_text())
        assert rec["config"]["train"]["gamma"] == v
        by_value.setdefault(v, []).append(rec["result"]["mean"])
    per = res.hyperparameters["gamma"].values
    for p in per:
        np.testing.assert_allclose(p.mean, np.mean(by_value[p.value]))
        np.testing.assert_allclose(p.std, np.std(by_value[p.value]))
    # the linear fit, independently: numpy's least squares through all (value, reward) points
    xs = [v for v, ys in by_value.items() for _ in ys]
    ys = [y for ys in by_value.values() for y in ys]
    slope, icpt = np.polyfit(xs, ys, 1)
    fit = res.hyperparameters["gamma"].fit
    np.testing.assert_allclose([fit.slope, fit.intercept], [slope, icpt], atol=1e-9)
    r = np.corrcoef(xs, ys)[0, 1]
    np.testing.assert_allclose(fit.r2, r**2, atol=1e-9)
    assert (out / "fig10.png").stat().st_size > 1000
    assert "gamma" in (out / "table3.md").read_text()
    # results.json is the returned result, read back by the typed reader
    saved = json.loads((out / "results.json").read_text())
    assert saved == res.to_json() and SensitivityResult.from_json(saved) == res
    # resume: nothing runs again, also after the study directory was moved
    moved = tmp_path / "elsewhere" / "sens"
    moved.parent.mkdir()
    out.rename(moved)
    stamps = {p: p.stat().st_mtime_ns for p in moved.rglob("*") if p.is_file()}
    res2 = sensitivity("stationkeep", pr, moved, workers=2, progress=False, trainer="sb3")
    assert res2.hyperparameters == res.hyperparameters
    assert res2.jobs == res2.finished == 4
    for p, t in stamps.items():  # no job retrained or re-recorded (results.json is rewritten)
        if p.parent.name == "jobs" or "runs" in p.parts:
            assert p.stat().st_mtime_ns == t, p
    assert not out.exists()


@pytest.mark.slow  # the default run keeps test_tiny_sensitivity_study (jobs through the pool)
def test_jax_sensitivity_batches_jobs_of_one_shape(tmp_path: Path) -> None:
    """``trainer: jax``: the jobs of one n_steps train as one program (a runner job each),
    yet every (config, seed) job is recorded as before and the study resumes job by job."""
    from opsrl.agents import jax_ppo
    from opsrl.agents.evaluate import evaluate
    from opsrl.config import from_dict
    from opsrl.studies.sensitivity import EVAL_SEED, batch_jobs

    pr = Preset(timesteps=24 * 64, seeds=2, episodes=10,
                grid=(("gamma", (0.9, 0.99)), ("n_steps", (32, 64))))  # fmt: skip
    out = tmp_path / "sens"
    rows = jobs_for("stationkeep", pr, out, trainer="jax")
    batches = batch_jobs(rows, out)
    # n_steps 64: gamma 0.9 and the baseline (gamma 0.99 = n_steps 64) x 2 seeds; n_steps 32
    assert sorted(len(m) for _, m in batches) == [2, 4]
    res = sensitivity("stationkeep", pr, out, workers=2, progress=False, trainer="jax")
    assert res.trainer == "jax" and res.finished == 6 and not res.failed
    for b, members in batches:
        assert (out / "jobs" / f"{b.id}.json").exists()
        for k, job in enumerate(members):
            rec = json.loads((out / "jobs" / f"{job.id}.json").read_text())
            assert rec["config"] == job.config and rec["result"]["batch"] == b.id
            # the recorded result is the evaluation of this member's own policy
            configs = [from_dict(m["train"]) for m in b.config["members"]]
            rel = jax_ppo.member_dirs(configs)[k]
            cfg, pol = jax_ppo.load_run(Path(b.context["run_dir"]) / rel)
            assert cfg == configs[k] and cfg.trainer == "jax"
            ev = evaluate(pol, "stationkeep", episodes=10, ic="random", seed=EVAL_SEED)
            assert ev.mean == rec["result"]["mean"]
    by_value: dict[float, list[float]] = {}
    for name, v, job in rows:
        if name == "gamma":
            by_value.setdefault(v, []).append(
                json.loads((out / "jobs" / f"{job.id}.json").read_text())["result"]["mean"]
            )
    for p in res.hyperparameters["gamma"].values:
        np.testing.assert_allclose(p.mean, np.mean(by_value[p.value]))
    # killed after the batch record, before its members' records: the rerun rebuilds the
    # same batch (same id), finds its result and records the members without training
    small = next(m for _, m in batches if len(m) == 2)
    before = {j.id: json.loads((out / "jobs" / f"{j.id}.json").read_text()) for j in small}
    for j in small:
        (out / "jobs" / f"{j.id}.json").unlink()
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "runs").rglob("policy.safetensors")}
    res2 = sensitivity("stationkeep", pr, out, workers=2, progress=False, trainer="jax")
    assert res2.hyperparameters == res.hyperparameters
    for j in small:
        assert json.loads((out / "jobs" / f"{j.id}.json").read_text()) == before[j.id]
    after = {p.name: p.stat().st_mtime_ns for p in (out / "runs").rglob("policy.safetensors")}
    assert after == mtimes  # nothing trained again
    assert batch_jobs(rows, out) == []  # every job has its result: nothing left to run
