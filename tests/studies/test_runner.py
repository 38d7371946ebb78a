"""The study runner: atomic per-job results, resume, failures, killed workers, Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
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


@pytest.mark.slow  # the default run keeps the local pool with a killed worker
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


# The child restores Python's Ctrl-C handler: a child inherits SIG_IGN for SIGINT when the
# suite runs with SIGINT ignored (`trap '' INT`, background jobs), and Python then installs
# none (issue 20).
INTERRUPTED_STUDY = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
from opsrl.studies.runner import Job, run_study
d, s = sys.argv[1], float(sys.argv[2])
jobs = [Job("tests.studies.runner_jobs:sleepy", {"x": i, "dir": d, "s": s}) for i in range(6)]
try:
    res = run_study(jobs, d + "/study", workers=2, progress=False)
    print("done", len(res.results))
except KeyboardInterrupt:
    print("interrupted")
"""


def _child(script: str, tmp_path: Path, *args: str) -> tuple[list[str], dict[str, str], Path]:
    import os
    import sys

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(root / "src")])}
    return [sys.executable, "-c", script, str(tmp_path), *args], env, root


def _wait_for(cond: Callable[[], bool], proc: subprocess.Popen[str], what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < 120 and proc.poll() is None, what
        time.sleep(0.2)


def _gone(pids: list[int]) -> None:
    for pid in pids:  # the workers are gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.parametrize(
    "sig",
    [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)],  # SIGTERM: test_jobs.py
    ids=["SIGINT", "SIGTERM"],
)
def test_ctrl_c_stops_the_pool_at_once_and_a_rerun_finishes(tmp_path: Path, sig: int) -> None:
    """Ctrl-C (or SIGTERM) while two jobs run: the study stops in seconds (the running jobs'
    workers are terminated, the queued jobs never start) instead of running the queue to its
    end."""
    cmd, env, root = _child(INTERRUPTED_STUDY, tmp_path)
    proc = subprocess.Popen([*cmd, "60"], cwd=root, env=env, stdout=subprocess.PIPE, text=True)
    _wait_for(lambda: len(list(tmp_path.glob("*.started"))) >= 2, proc, "the jobs did not start")
    pids = [int(p.read_text()) for p in tmp_path.glob("*.started")]
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=30)  # the 60 s jobs are not waited for
    assert out.strip() == "interrupted"
    assert len(list(tmp_path.glob("*.started"))) == 2  # nothing queued ran after Ctrl-C
    _gone(pids)
    rerun = subprocess.run([*cmd, "0"], cwd=root, env=env, capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert rerun.stdout.strip() == "done 6", rerun.stderr[-2000:]


INTERRUPTED_COMPARE = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
from pathlib import Path
from opsrl.studies import compare as cmp
from opsrl.tasks.base import get_task
d, s = sys.argv[1], float(sys.argv[2])
specs = {f"agent {i}": [(None, {"i": i, "dir": d, "s": 0.0 if i == 0 else s})] for i in range(3)}
log = lambda m: print(m, file=sys.stderr)
try:
    ev = cmp.process_evaluations(Path(d) / "cmp", get_task("leo"), specs, 1, 2, log,
                                 fn="tests.studies.runner_jobs:sleepy_eval")
    print("done", len(ev), sorted({e[0][1]["mean"] for e in ev.values()}))
except KeyboardInterrupt:
    print("interrupted")
"""


def test_ctrl_c_stops_compares_pool_at_once_keeps_finished_parts_and_a_rerun_finishes(
    tmp_path: Path,
) -> None:
    """Compare's process-backend evaluations run on the same runner: after Ctrl-C the finished
    evaluations are parts on disk, the running ones are terminated, the queued ones never
    start, and a rerun runs only what is missing."""
    cmd, env, root = _child(INTERRUPTED_COMPARE, tmp_path)
    parts = tmp_path / "cmp" / "parts"
    started = tmp_path / "started.log"

    def lines() -> list[list[str]]:
        return [ln.split() for ln in started.read_text().splitlines()] if started.exists() else []

    proc = subprocess.Popen([*cmd, "60"], cwd=root, env=env, stdout=subprocess.PIPE, text=True)
    # agent 0's two evaluations finish at once, then agent 1's two run (60 s each)
    _wait_for(lambda: len(lines()) >= 4, proc, "the evaluations did not start")
    _wait_for(lambda: len(list(parts.glob("eval-*.json"))) >= 2, proc, "no part was written")
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert out.strip() == "interrupted"
    assert sorted(p.name for p in parts.glob("*.json")) == [
        "eval-agent-0-basilisk-demo.json",
        "eval-agent-0-basilisk-random.json",
    ]
    assert sorted((a, ic) for a, ic, _ in lines()) == [
        ("0", "demo"), ("0", "random"), ("1", "demo"), ("1", "random")
    ]  # fmt: skip
    _gone([int(pid) for a, _, pid in lines() if a == "1"])
    rerun = subprocess.run([*cmd, "0"], cwd=root, env=env, capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert rerun.stdout.strip() == "done 6 [0.0, 1.0, 2.0]", rerun.stderr[-2000:]
    assert "eval-agent-0-basilisk-demo: kept from" in rerun.stderr
    runs = sorted((a, ic) for a, ic, _ in lines())  # agent 0 ran once, agent 1 twice (rerun)
    assert runs == sorted([("0", "demo"), ("0", "random")] + 2 * [("1", "demo"), ("1", "random")]
                          + [("2", "demo"), ("2", "random")])  # fmt: skip
    assert len(list(parts.glob("eval-*.json"))) == 6
