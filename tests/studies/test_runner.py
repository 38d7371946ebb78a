"""The study runner: atomic per-job results, resume, failures, killed workers, Ray."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from opsrl.studies.runner import Job, job_id, run_study

FN = "tests.studies.runner_jobs:square"


def _jobs(tmp_path: Path, n: int, **extra: object) -> list[Job]:
    jobs = [Job(FN, {"x": i, "log": str(tmp_path / "log.txt")}) for i in range(n)]
    if extra:
        jobs[1] = Job(FN, {**jobs[1].config, **extra})
    return jobs


def _check_complete(tmp_path: Path, study: Path, jobs: list[Job], res: object) -> None:
    assert set(res.results) == {j.id for j in jobs}  # type: ignore[attr-defined]
    for j in jobs:
        rec = json.loads((study / "jobs" / f"{j.id}.json").read_text())
        assert rec["config"] == j.config
        assert rec["result"]["y"] == j.config["x"] ** 2
    assert len(list((study / "jobs").glob("*.json"))) == len(jobs)


def test_job_id_is_a_hash_of_function_and_config() -> None:
    assert job_id(FN, {"a": 1, "b": 2}) == job_id(FN, {"b": 2, "a": 1})
    assert job_id(FN, {"a": 1}) != job_id(FN, {"a": 2})
    assert len(Job(FN, {"a": 1}).id) == 16


def test_failures_are_recorded_and_a_rerun_resumes(tmp_path: Path) -> None:
    study = tmp_path / "study"
    jobs = _jobs(tmp_path, 4, fail=True)
    res = run_study(jobs, study, workers=2, progress=False)
    assert set(res.results) == {jobs[i].id for i in (0, 2, 3)}
    rec = json.loads((study / "jobs" / f"{jobs[1].id}.failed.json").read_text())
    assert rec["config"]["fail"] is True and "fails on purpose" in rec["traceback"]
    with pytest.raises(Exception, match="1 job"):
        res.raise_if_failed()
    # rerun: finished jobs are skipped (not run again), the failing one is retried
    res2 = run_study(jobs, study, workers=2, progress=False)
    assert res2.ran == [jobs[1].id] and jobs[1].id in res2.failed
    lines = (tmp_path / "log.txt").read_text().split()
    assert sorted(lines) == ["0", "2", "3"]  # each finished job ran exactly once


def test_local_pool_survives_a_killed_worker(tmp_path: Path) -> None:
    study = tmp_path / "study"
    jobs = _jobs(tmp_path, 6, kill_marker=str(tmp_path / "killed"))
    res = run_study(jobs, study, workers=2, progress=True)
    assert (tmp_path / "killed").exists()
    assert not res.failed
    _check_complete(tmp_path, study, jobs, res)


def test_ray_survives_a_killed_worker(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    study = tmp_path / "study"
    jobs = _jobs(tmp_path, 6, kill_marker=str(tmp_path / "killed"))
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    except Exception as e:  # pragma: no cover - environment-dependent
        pytest.skip(f"ray cannot start here: {e}")
    try:
        res = run_study(jobs, study, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert (tmp_path / "killed").exists()
    assert not res.failed
    _check_complete(tmp_path, study, jobs, res)


INTERRUPTED_STUDY = """
import sys
from opsrl.studies.runner import Job, run_study
d, s = sys.argv[1], float(sys.argv[2])
jobs = [Job("tests.studies.runner_jobs:sleepy", {"x": i, "dir": d, "s": s}) for i in range(6)]
try:
    res = run_study(jobs, d + "/study", workers=2, progress=False)
    print("done", len(res.results))
except KeyboardInterrupt:
    print("interrupted")
"""


def test_ctrl_c_stops_the_pool_at_once_and_a_rerun_finishes(tmp_path: Path) -> None:
    """Ctrl-C while two jobs run: the study stops in seconds (the running jobs' workers are
    terminated, the queued jobs never start) instead of running the queue to its end."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(root / "src")])}
    cmd = [sys.executable, "-c", INTERRUPTED_STUDY, str(tmp_path)]
    proc = subprocess.Popen([*cmd, "60"], cwd=root, env=env, stdout=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while len(list(tmp_path.glob("*.started"))) < 2:
        assert time.monotonic() - t0 < 120 and proc.poll() is None, "the jobs did not start"
        time.sleep(0.2)
    pids = [int(p.read_text()) for p in tmp_path.glob("*.started")]
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)  # the 60 s jobs are not waited for
    assert out.strip() == "interrupted"
    assert len(list(tmp_path.glob("*.started"))) == 2  # nothing queued ran after Ctrl-C
    for pid in pids:  # the workers are gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    rerun = subprocess.run([*cmd, "0"], cwd=root, env=env, capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert rerun.stdout.strip() == "done 6", rerun.stderr[-2000:]
