"""A study is a grid of independent jobs (config x seed) run by :mod:`opsrl.jobs`.

This module only fixes where a study keeps its results: ``STUDY_DIR/jobs/<id>.json`` (the
job's function, config and result; failures as ``<id>.failed.json``). Everything else (the
local pool or Ray, retries of killed workers, Ctrl-C and SIGTERM, the progress bar, joining a
``ray start`` cluster) is :func:`opsrl.jobs.run_jobs`'s, shared with compare, dispersions and
``opsrl gap leo``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from opsrl.jobs import BACKENDS, Job, JobsResult, ResultCache, job_id, run_job, run_jobs

__all__ = [
    "BACKENDS",
    "Job",
    "StudyResult",
    "job_id",
    "load_results",
    "record_result",
    "run_job",
    "run_study",
    "study_cache",
]

StudyResult = JobsResult
"""What :func:`run_study` found and did (results, failed and ran are keyed by job id)."""


def study_cache(study_dir: Path | str) -> ResultCache:
    """The resume cache of a study: ``study_dir/jobs``."""
    return ResultCache(Path(study_dir) / "jobs")


def load_results(study_dir: Path | str, jobs: Iterable[Job]) -> dict[str, dict[str, Any]]:
    """The results recorded under ``study_dir/jobs`` for those of ``jobs`` that have one."""
    cache = study_cache(study_dir)
    out = {}
    for job in jobs:
        found = cache.get(job.key)
        if found is not None:
            out[job.key] = found
    return out


def record_result(study_dir: Path | str, job: Job, result: dict[str, Any]) -> None:
    """Record ``job``'s result atomically as :func:`run_study` does (a rerun skips the job).

    For a study that runs several jobs as one (a batched program) and records each.
    """
    study_cache(study_dir).put(job.key, result, job)


def run_study(
    jobs: Iterable[Job],
    study_dir: Path | str,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retries: int = 2,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> StudyResult:
    """Run every job of ``jobs`` without a result in ``study_dir/jobs``.

    Args:
        jobs: the grid; duplicates (same id) run once.
        study_dir: directory of the study (``jobs/`` is created inside it).
        backend: ``"local"`` (process pool) or ``"ray"``.
        workers: processes (local) or CPUs of a new local Ray instance; default: CPU count.
        address: ``HOST:PORT`` of a running Ray cluster (``backend="ray"`` only).
        retries: re-runs of a job whose worker died before it is recorded as failed.
        progress: show a progress bar (done / failed / remaining, ETA).
        log: receives one line per failed job.
    """
    return run_jobs(
        jobs,
        study_cache(study_dir),
        backend=backend,
        workers=workers,
        address=address,
        retries=retries,
        progress=progress,
        log=log,
    )
