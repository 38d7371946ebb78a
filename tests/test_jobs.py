"""The job runner's own pieces: the resume cache's layouts, named jobs, callbacks, signals.

The pool's behaviour under failures, killed workers and Ctrl-C is tested through its users in
tests/studies/test_runner.py (studies and compare); a real Ray cluster in
tests/test_jobs_ray_cluster.py.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import pytest

from opsrl.errors import ConfigError
from opsrl.jobs import Job, ResultCache, run_jobs

FN = "tests.studies.runner_jobs:square"


def test_the_cache_keeps_records_or_plain_results_and_drops_old_failures(tmp_path: Path) -> None:
    job = Job(FN, {"x": 3})
    study = ResultCache(tmp_path / "jobs")
    assert study.get(job.key) is None
    study.put_failure(job.key, job, "ValueError: no", "tb")
    assert study.failed_path(job.key).exists()
    study.put(job.key, {"y": 9}, job)
    assert json.loads(study.path(job.key).read_text()) == {
        "fn": FN,
        "config": {"x": 3},
        "result": {"y": 9},
    }
    assert study.get(job.key) == {"y": 9} and not study.failed_path(job.key).exists()
    parts = ResultCache(tmp_path / "parts", plain=True)  # compare's parts: the data itself
    parts.put("eval-ppo-demo", {"mean": 0.5})
    assert json.loads((tmp_path / "parts" / "eval-ppo-demo.json").read_text()) == {"mean": 0.5}
    assert parts.get("eval-ppo-demo") == {"mean": 0.5}
    assert not list(tmp_path.rglob(".*.tmp"))  # written through a renamed temporary file
    memory = ResultCache(None)
    memory.put("a", {"y": 1})
    assert memory.get("a") == {"y": 1} and memory.get("b") is None


def test_named_jobs_callbacks_and_the_sigterm_handler(tmp_path: Path) -> None:
    jobs = [Job(FN, {"x": i}, name=f"sq-{i}") for i in range(3)]
    ticks: list[tuple[int, int]] = []
    seen: list[str] = []

    def on_result(job: Job, result: dict[str, Any]) -> None:
        assert result["y"] == job.config["x"] ** 2
        seen.append(job.key)

    before = signal.getsignal(signal.SIGTERM)
    res = run_jobs(jobs, workers=2, progress=lambda d, n: ticks.append((d, n)), on_result=on_result)
    assert signal.getsignal(signal.SIGTERM) is before  # only changed while jobs run
    assert {k: r["y"] for k, r in res.results.items()} == {"sq-0": 0, "sq-1": 1, "sq-2": 4}
    assert sorted(seen) == sorted(res.ran) == ["sq-0", "sq-1", "sq-2"]
    assert ticks == [(1, 3), (2, 3), (3, 3)]
    # with a cache a rerun runs nothing; a named job is found by its name, not its config
    cache = ResultCache(tmp_path)
    run_jobs(jobs, cache, workers=2, progress=False)
    again = run_jobs([Job(FN, {"x": 7}, name="sq-1")], cache, progress=False)
    assert again.ran == [] and again.results["sq-1"]["y"] == 1


def test_bad_backend_and_address_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="backend='dask'"):
        run_jobs([Job(FN, {"x": 1})], backend="dask")
    with pytest.raises(ConfigError, match="needs --backend ray"):
        run_jobs([Job(FN, {"x": 1})], address="127.0.0.1:6379")
