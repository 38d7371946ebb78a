"""A study is a grid of independent jobs (config x seed), run on a process pool or on Ray.

Each job is a plain-data :class:`Job`: an importable function (``"module:function"``) and a
JSON-able config; its id is a hash of both, so the same config always names the same result.
:func:`run_study` runs every job that has no result yet under ``STUDY_DIR/jobs/<id>.json``
(written atomically by the driver when the job returns), so re-running an interrupted or
partly failed study skips what finished and loses nothing. A job that raises is recorded in
``jobs/<id>.failed.json`` (config and traceback) and does not stop the others; a job whose
worker process dies (killed, out of memory) is retried on a fresh worker up to ``retries``
times, then recorded as failed the same way.

Backends: ``local`` (default), a :class:`concurrent.futures.ProcessPoolExecutor` with a
``forkserver`` context (torch limited to one thread per worker); ``ray``, Ray tasks
(``pip install opsrl[ray]``, imported only here) on a local instance or, with ``address``, on
a running cluster (``ray start --head``; the study directory lives on the driver).
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import importlib
import json
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from opsrl.errors import ConfigError

__all__ = [
    "Job",
    "StudyResult",
    "job_id",
    "load_results",
    "record_result",
    "run_job",
    "run_study",
]

BACKENDS = ("local", "ray")


def job_id(fn: str, config: dict[str, Any]) -> str:
    """16 hex digits of the SHA-256 of the job's function and canonical JSON config."""
    text = json.dumps({"fn": fn, "config": config}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Job:
    """One independent unit of a study: ``fn(config) -> dict`` (plain data both ways)."""

    fn: str
    """Importable function, ``"package.module:function"``."""
    config: dict[str, Any] = field(default_factory=dict)
    """JSON-able keyword configuration passed as the function's single argument."""
    context: dict[str, Any] = field(default_factory=dict, compare=False)
    """JSON-able entries added to ``config`` when the job runs but not part of its identity:
    where it writes (a run directory inside the study), so a moved study still finds its
    finished jobs."""

    def call_config(self) -> dict[str, Any]:
        """The function's argument: ``config`` and ``context`` together."""
        return {**self.config, **self.context}

    @property
    def id(self) -> str:
        """The job's identity: :func:`job_id` of its function and config."""
        return job_id(self.fn, self.config)


@dataclass
class StudyResult:
    """What :func:`run_study` found and did.

    Attributes:
        results: job id -> the job's result (finished now or before).
        failed: job id -> failure record (config, error, traceback).
        ran: ids of the jobs run by this call (the rest were kept from disk).
        wall_s: wall-clock seconds of this call.
    """

    results: dict[str, dict[str, Any]]
    failed: dict[str, dict[str, Any]]
    ran: list[str]
    wall_s: float

    def raise_if_failed(self) -> None:
        """ConfigError naming the first failed job (its error and where the traceback is)."""
        if self.failed:
            jid, rec = next(iter(self.failed.items()))
            raise ConfigError(
                "study",
                jid,
                f"{len(self.failed)} job(s) failed, first: {rec['error']} (config "
                f"{rec['config']}; traceback in {rec.get('path')}); rerun to retry them",
            )


def run_job(fn: str, config: dict[str, Any]) -> dict[str, Any]:
    """Import ``fn`` and call it on ``config`` in this process (what a worker runs)."""
    module, _, name = fn.partition(":")
    func = getattr(importlib.import_module(module), name)
    t0 = time.perf_counter()
    out = func(dict(config))
    if not isinstance(out, dict):
        raise TypeError(f"job function {fn} returned {type(out).__name__}, not a dict")
    out.setdefault("wall_s", time.perf_counter() - t0)
    return out


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_json_default))
    tmp.replace(path)


def _json_default(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON-able: {type(x).__name__}")


class _Book:
    """The study directory's job records and the progress display."""

    def __init__(self, study_dir: Path, jobs: dict[str, Job], progress: bool) -> None:
        self.dir = Path(study_dir) / "jobs"
        self.jobs = jobs
        self.results: dict[str, dict[str, Any]] = {}
        self.failed: dict[str, dict[str, Any]] = {}
        self.ran: list[str] = []
        for jid in jobs:
            path = self.dir / f"{jid}.json"
            if path.exists():
                self.results[jid] = json.loads(path.read_text())["result"]
        self._bar: Any = None
        self._task: Any = None
        if progress:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
            )

    def pending(self) -> list[str]:
        return [j for j in self.jobs if j not in self.results]

    def __enter__(self) -> _Book:
        if self._bar is not None:
            self._bar.start()
            self._task = self._bar.add_task(self._label(), total=len(self.jobs))
            self._bar.update(self._task, completed=len(self.results))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()

    def _label(self) -> str:
        n = len(self.jobs)
        rest = n - len(self.results) - len(self.failed)
        return f"done {len(self.results)} failed {len(self.failed)} remaining {rest}"

    def _tick(self) -> None:
        if self._bar is not None:
            done = len(self.results) + len(self.failed)
            self._bar.update(self._task, completed=done, description=self._label())

    def done(self, jid: str, result: dict[str, Any]) -> None:
        job = self.jobs[jid]
        rec = {"fn": job.fn, "config": job.config, "result": result}
        _write_json(self.dir / f"{jid}.json", rec)
        (self.dir / f"{jid}.failed.json").unlink(missing_ok=True)
        self.results[jid] = result
        self.ran.append(jid)
        self._tick()

    def fail(self, jid: str, error: str, tb: str) -> None:
        job = self.jobs[jid]
        path = self.dir / f"{jid}.failed.json"
        rec = {"fn": job.fn, "config": job.config, "error": error, "traceback": tb}
        _write_json(path, rec)
        self.failed[jid] = {**rec, "path": str(path)}
        self.ran.append(jid)
        self._tick()


def load_results(study_dir: Path, jobs: Iterable[Job]) -> dict[str, dict[str, Any]]:
    """The results recorded under ``study_dir/jobs`` for those of ``jobs`` that have one."""
    out = {}
    for job in jobs:
        path = Path(study_dir) / "jobs" / f"{job.id}.json"
        if path.exists():
            out[job.id] = json.loads(path.read_text())["result"]
    return out


def record_result(study_dir: Path, job: Job, result: dict[str, Any]) -> None:
    """Record ``job``'s result atomically as :func:`run_study` does (a rerun skips the job).

    For a study that runs several jobs as one (a batched program) and records each.
    """
    rec = {"fn": job.fn, "config": job.config, "result": result}
    _write_json(Path(study_dir) / "jobs" / f"{job.id}.json", rec)


def run_study(
    jobs: Iterable[Job],
    study_dir: Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retries: int = 2,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> StudyResult:
    """Run every job of ``jobs`` without a result in ``study_dir/jobs``; see the module doc.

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
    if backend not in BACKENDS:
        raise ConfigError("backend", backend, f"choose one of {list(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError("address", address, "needs --backend ray")
    unique = {j.id: j for j in jobs}
    t0 = time.perf_counter()
    with _Book(study_dir, unique, progress) as book:
        todo = book.pending()
        if todo:
            runner = _run_ray if backend == "ray" else _run_local
            runner(book, todo, workers, address, retries)
    for jid, rec in book.failed.items():
        if log is not None:
            log(f"job {jid} failed: {rec['error']} (config {rec['config']}); see {rec['path']}")
    return StudyResult(book.results, book.failed, book.ran, time.perf_counter() - t0)


def _run_local(
    book: _Book, todo: Sequence[str], workers: int | None, address: str | None, retries: int
) -> None:
    n = max(1, min(len(todo), workers or os.cpu_count() or 1))
    ctx = multiprocessing.get_context("forkserver")
    crashes = dict.fromkeys(todo, 0)
    queue = list(todo)
    while queue:
        broken: list[str] = []
        with concurrent.futures.ProcessPoolExecutor(
            n, mp_context=ctx, initializer=_worker_init
        ) as ex:
            futs = {
                ex.submit(run_job, book.jobs[j].fn, book.jobs[j].call_config()): j for j in queue
            }
            try:
                for fut in concurrent.futures.as_completed(futs):
                    jid = futs[fut]
                    try:
                        book.done(jid, fut.result())
                    except BrokenProcessPool:
                        broken.append(jid)  # a worker died: it may or may not be the cause
                    except Exception as e:
                        tb = "".join(traceback.format_exception(e))
                        book.fail(jid, f"{type(e).__name__}: {e}", tb)
            except BaseException:  # Ctrl-C / SIGTERM: stop now; finished jobs are on disk
                _stop_workers(ex)
                raise
        queue = []
        for jid in broken:
            crashes[jid] += 1
            if crashes[jid] > retries:
                why = f"worker process died {crashes[jid]} times (killed or out of memory)"
                book.fail(jid, why, "")
            else:
                queue.append(jid)


def _stop_workers(ex: concurrent.futures.ProcessPoolExecutor) -> None:
    """Cancel the queued jobs and terminate the running ones (their work is lost, not kept).

    Without this, leaving the executor's ``with`` on an interrupt waits for every queued job
    to run (``shutdown(wait=True)``), whose results would then not even be recorded.
    """
    workers = list((getattr(ex, "_processes", None) or {}).values())  # CPython's pid -> Process
    ex.shutdown(wait=False, cancel_futures=True)
    for w in workers:
        w.terminate()
    for w in workers:
        w.join(timeout=10)


def _run_ray(
    book: _Book, todo: Sequence[str], workers: int | None, address: str | None, retries: int
) -> None:
    try:
        import ray
    except ImportError as e:
        raise ConfigError("backend", "ray", "needs Ray: pip install 'opsrl[ray]'") from e
    started = False
    if not ray.is_initialized():
        env = {"PYTHONPATH": os.pathsep.join(p for p in _python_path() if p)}
        if address is not None:
            ray.init(address=address, runtime_env={"env_vars": env})
        else:
            ray.init(num_cpus=workers or os.cpu_count(), runtime_env={"env_vars": env})
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=False)(_ray_job)
        refs = {remote.remote(book.jobs[j].fn, book.jobs[j].call_config()): j for j in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                jid = refs[ref]
                try:
                    book.done(jid, ray.get(ref))
                except ray.exceptions.RayTaskError as e:
                    cause = e.cause if e.cause is not None else e
                    book.fail(jid, f"{type(cause).__name__}: {cause}", str(e))
                except ray.exceptions.RayError as e:  # worker died more than `retries` times
                    book.fail(jid, f"{type(e).__name__}: {e}", "")
    finally:
        if started:
            ray.shutdown()


def _ray_job(fn: str, config: dict[str, Any]) -> dict[str, Any]:
    _worker_init()
    return run_job(fn, config)


def _python_path() -> list[str]:
    import sys

    return [os.path.abspath(p) for p in sys.path if p and os.path.isdir(p)]
