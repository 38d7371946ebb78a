"""The one job runner: independent jobs on a local process pool or on Ray, resumable.

Studies (:mod:`opsrl.studies`), ``opsrl compare``'s process-backend evaluations, procedure
dispersions (:func:`opsrl.procedures.verify.disperse`) and ``opsrl gap leo`` all run their
grids here, so they share one behaviour:

* **Jobs are plain data.** A :class:`Job` is an importable function (``"module:function"``)
  and a JSON-able config; its id is a hash of both, so the same config always names the same
  result. A job may carry a ``name`` (a file name of its own) instead.
* **One resume cache.** :class:`ResultCache` keeps each finished job's result as one JSON
  file, written atomically by the driver when the job returns; :func:`run_jobs` runs only the
  jobs without one, so a rerun of an interrupted or partly failed grid skips what finished.
  A job that raises is recorded next to it (``<key>.failed.json``: config and traceback) and
  does not stop the others; a job whose worker process dies (killed, out of memory, its Ray
  node lost) is retried on a fresh worker up to ``retries`` times, then recorded as failed.
* **One Ctrl-C / SIGTERM behaviour.** The first SIGINT (or SIGTERM, which is raised as
  :class:`KeyboardInterrupt` while jobs run unless the caller handles it already) cancels
  every queued job, terminates the running workers (their unfinished work is lost) and
  re-raises; what finished is on disk, and a rerun completes the grid.

Backends: ``local`` (default), a :class:`concurrent.futures.ProcessPoolExecutor` with a
``forkserver`` context (a clean interpreter forks the workers: no inherited JAX or numba
threads; torch limited to one thread per worker); ``ray``, Ray tasks (``pip install
opsrl[ray]``, imported only here) on a new local instance or, with ``address``, on a running
cluster (``ray start --head``; the cache lives on the driver). Ray 2.60's ``ray start`` turns
token authentication on when a token exists (``~/.ray/auth_token``, which any local
``ray.init()`` creates), but a client given an explicit address sends its token only with
``RAY_AUTH_MODE=token``; :func:`run_jobs` therefore enables token mode itself when a token is
available and ``RAY_AUTH_MODE`` is unset (what Ray does for ``address="auto"``), and a cluster
it still cannot join is one :class:`~opsrl.errors.ConfigError` saying what to set.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import hashlib
import importlib
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from opsrl.errors import ConfigError

__all__ = [
    "BACKENDS",
    "Job",
    "JobsResult",
    "ResultCache",
    "job_id",
    "run_job",
    "run_jobs",
    "write_json",
]

BACKENDS = ("local", "ray")

Progress = Callable[[int, int], None]
"""Called with (finished or failed jobs, all jobs) after each job."""


def job_id(fn: str, config: dict[str, Any]) -> str:
    """16 hex digits of the SHA-256 of the job's function and canonical JSON config."""
    text = json.dumps({"fn": fn, "config": config}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Job:
    """One independent unit of work: ``fn(config) -> dict`` (plain data both ways)."""

    fn: str
    """Importable function, ``"package.module:function"``."""
    config: dict[str, Any] = field(default_factory=dict)
    """JSON-able keyword configuration passed as the function's single argument."""
    context: dict[str, Any] = field(default_factory=dict, compare=False)
    """JSON-able entries added to ``config`` when the job runs but not part of its identity:
    where it writes (a run directory inside the study), so a moved study still finds its
    finished jobs."""
    name: str | None = field(default=None, compare=False)
    """The job's file name in the cache (without ``.json``); default: its :attr:`id`."""

    def call_config(self) -> dict[str, Any]:
        """The function's argument: ``config`` and ``context`` together."""
        return {**self.config, **self.context}

    @property
    def id(self) -> str:
        """The job's identity: :func:`job_id` of its function and config."""
        return job_id(self.fn, self.config)

    @property
    def key(self) -> str:
        """Where its result is kept: ``name`` if it has one, else :attr:`id`."""
        return self.name or self.id


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (a temporary file, then a rename)."""
    path = Path(path)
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


class ResultCache:
    """Finished jobs' results, one JSON file per job key, each written atomically.

    Two record layouts: by default ``{"fn", "config", "result"}`` (a study's ``jobs/<id>.json``:
    the file says which job it answers); with ``plain=True`` the result itself (compare's
    ``parts/<name>.json``, read by the report). ``directory=None`` keeps results in memory
    only (a grid that is not resumed, such as a dispersion run).
    """

    def __init__(self, directory: Path | str | None, *, plain: bool = False) -> None:
        self.dir = Path(directory) if directory is not None else None
        self.plain = plain
        self._memory: dict[str, dict[str, Any]] = {}

    def path(self, key: str) -> Path:
        """The result file of ``key``."""
        if self.dir is None:
            raise ValueError("an in-memory cache has no files")
        return self.dir / f"{key}.json"

    def failed_path(self, key: str) -> Path:
        """The failure record of ``key`` (config, error, traceback)."""
        return self.path(key).with_name(f"{key}.failed.json")

    def get(self, key: str) -> dict[str, Any] | None:
        """The recorded result of ``key``, None if it has none."""
        if self.dir is None:
            return self._memory.get(key)
        path = self.path(key)
        if not path.exists():
            return None
        data = json.loads(path.read_text())
        return data if self.plain else data["result"]

    def put(self, key: str, result: dict[str, Any], job: Job | None = None) -> None:
        """Record ``result`` for ``key`` atomically (and drop an earlier failure record)."""
        if self.dir is None:
            self._memory[key] = result
            return
        if self.plain:
            rec = result
        else:
            rec = {"fn": job.fn if job else None, "config": job.config if job else {}}
            rec["result"] = result
        write_json(self.path(key), rec)
        self.failed_path(key).unlink(missing_ok=True)

    def put_failure(self, key: str, job: Job, error: str, tb: str) -> dict[str, Any]:
        """Record that ``job`` failed; returns the record (with ``path`` where it is kept)."""
        rec: dict[str, Any] = {"fn": job.fn, "config": job.config, "error": error, "traceback": tb}
        if self.dir is None:
            return {**rec, "path": None}
        write_json(self.failed_path(key), rec)
        return {**rec, "path": str(self.failed_path(key))}


@dataclass
class JobsResult:
    """What :func:`run_jobs` found and did.

    Attributes:
        results: job key -> the job's result (finished now or before).
        failed: job key -> failure record (fn, config, error, traceback, path).
        ran: keys of the jobs run by this call (the rest were kept from the cache).
        wall_s: wall-clock seconds of this call.
    """

    results: dict[str, dict[str, Any]]
    failed: dict[str, dict[str, Any]]
    ran: list[str]
    wall_s: float

    def raise_if_failed(self, what: str = "study") -> None:
        """ConfigError naming the first failed job (its error and where the traceback is)."""
        if self.failed:
            jid, rec = next(iter(self.failed.items()))
            where = f"; traceback in {rec['path']}" if rec.get("path") else ""
            raise ConfigError(
                what,
                jid,
                f"{len(self.failed)} job(s) failed, first: {rec['error']} (config "
                f"{rec['config']}{where}); rerun to retry them",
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


class _Book:
    """The jobs' records (through the cache) and the progress display of one call."""

    def __init__(
        self,
        cache: ResultCache,
        jobs: dict[str, Job],
        progress: bool | Progress,
        on_result: Callable[[Job, dict[str, Any]], None] | None,
    ) -> None:
        self.cache = cache
        self.jobs = jobs
        self.results: dict[str, dict[str, Any]] = {}
        self.failed: dict[str, dict[str, Any]] = {}
        self.ran: list[str] = []
        self.on_result = on_result
        for key in jobs:
            found = cache.get(key)
            if found is not None:
                self.results[key] = found
        self._callback = progress if callable(progress) else None
        self._bar: Any = None
        self._task: Any = None
        if progress is True:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as Bar

            self._bar = Bar(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
            )

    def pending(self) -> list[str]:
        return [k for k in self.jobs if k not in self.results]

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
        done = len(self.results) + len(self.failed)
        if self._bar is not None:
            self._bar.update(self._task, completed=done, description=self._label())
        if self._callback is not None:
            self._callback(done, len(self.jobs))

    def done(self, key: str, result: dict[str, Any]) -> None:
        job = self.jobs[key]
        self.cache.put(key, result, job)
        self.results[key] = result
        self.ran.append(key)
        if self.on_result is not None:
            self.on_result(job, result)
        self._tick()

    def fail(self, key: str, error: str, tb: str) -> None:
        self.failed[key] = self.cache.put_failure(key, self.jobs[key], error, tb)
        self.ran.append(key)
        self._tick()


def run_jobs(
    jobs: Iterable[Job],
    cache: ResultCache | None = None,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retries: int = 2,
    fresh_workers: bool = False,
    progress: bool | Progress = True,
    on_result: Callable[[Job, dict[str, Any]], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> JobsResult:
    """Run every job of ``jobs`` without a result in ``cache``; see the module doc.

    Args:
        jobs: the grid; duplicates (same key) run once.
        cache: where results are kept and found (default: in memory, nothing resumed).
        backend: ``"local"`` (process pool) or ``"ray"``.
        workers: processes (local) or CPUs of a new local Ray instance; default: CPU count.
        address: ``HOST:PORT`` of a running Ray cluster (``backend="ray"`` only).
        retries: re-runs of a job whose worker died before it is recorded as failed.
        fresh_workers: one process per job (one Basilisk simulation per process).
        progress: show a progress bar (done / failed / remaining, ETA), or a callable
            receiving (done, total) after each job, or False.
        on_result: called with each job and its result as it is recorded.
        log: receives one line per failed job.

    Raises:
        KeyboardInterrupt: on SIGINT or SIGTERM, after cancelling the queued jobs and
            terminating the running workers (finished jobs are in ``cache``).
    """
    if backend not in BACKENDS:
        raise ConfigError("backend", backend, f"choose one of {list(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError("address", address, "needs --backend ray")
    cache = cache if cache is not None else ResultCache(None)
    unique = {j.key: j for j in jobs}
    t0 = time.perf_counter()
    with _Book(cache, unique, progress, on_result) as book, _sigterm_raises():
        todo = book.pending()
        if todo:
            runner = _run_ray if backend == "ray" else _run_local
            runner(book, todo, workers, address, retries, fresh_workers)
    for key, rec in book.failed.items():
        if log is not None:
            where = f"; see {rec['path']}" if rec.get("path") else ""
            log(f"job {key} failed: {rec['error']} (config {rec['config']}){where}")
    return JobsResult(book.results, book.failed, book.ran, time.perf_counter() - t0)


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While jobs run, SIGTERM raises KeyboardInterrupt (if nobody else handles it)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_local(
    book: _Book,
    todo: Sequence[str],
    workers: int | None,
    address: str | None,
    retries: int,
    fresh_workers: bool,
) -> None:
    n = max(1, min(len(todo), workers or os.cpu_count() or 1))
    ctx = multiprocessing.get_context("forkserver")
    crashes = dict.fromkeys(todo, 0)
    queue = list(todo)
    per_child = 1 if fresh_workers else None
    while queue:
        broken: list[str] = []
        with concurrent.futures.ProcessPoolExecutor(
            n, mp_context=ctx, initializer=_worker_init, max_tasks_per_child=per_child
        ) as ex:
            futs = {
                ex.submit(run_job, book.jobs[k].fn, book.jobs[k].call_config()): k for k in queue
            }
            try:
                for fut in concurrent.futures.as_completed(futs):
                    key = futs[fut]
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken.append(key)  # a worker died: it may or may not be the cause
                    except Exception as e:
                        tb = "".join(traceback.format_exception(e))
                        book.fail(key, f"{type(e).__name__}: {e}", tb)
                    else:
                        book.done(key, result)
            except BaseException:  # Ctrl-C / SIGTERM: stop now; finished jobs are on disk
                _stop_workers(ex)
                raise
        queue = []
        for key in broken:
            crashes[key] += 1
            if crashes[key] > retries:
                why = f"worker process died {crashes[key]} times (killed or out of memory)"
                book.fail(key, why, "")
            else:
                queue.append(key)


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
    book: _Book,
    todo: Sequence[str],
    workers: int | None,
    address: str | None,
    retries: int,
    fresh_workers: bool,
) -> None:
    try:
        import ray
    except ImportError as e:
        raise ConfigError("backend", "ray", "needs Ray: pip install 'opsrl[ray]'") from e
    started = not ray.is_initialized()
    if started:
        connect_ray(address, workers)
    try:
        options: dict[str, Any] = {"num_cpus": 1, "max_retries": retries}
        if fresh_workers:
            options["max_calls"] = 1
        remote = ray.remote(retry_exceptions=False, **options)(_ray_job)
        refs = {remote.remote(book.jobs[k].fn, book.jobs[k].call_config()): k for k in todo}
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    _record_ray(ray, book, refs[ref], ref)
        except BaseException:  # Ctrl-C / SIGTERM: cancel what is queued or running
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


def _record_ray(ray: Any, book: _Book, key: str, ref: Any) -> None:
    try:
        result = ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        cause = e.cause if e.cause is not None else e
        book.fail(key, f"{type(cause).__name__}: {cause}", str(e))
    except ray.exceptions.RayError as e:  # worker or node died more than `retries` times
        book.fail(key, f"{type(e).__name__}: {e}", "")
    else:
        book.done(key, result)


AUTH_HELP = (
    "if the cluster was started with `ray start` and a token (Ray 2.60 turns token "
    "authentication on when ~/.ray/auth_token exists), give this machine the head's token "
    "(`ray get-auth-token` on the head) in ~/.ray/auth_token, RAY_AUTH_TOKEN_PATH or "
    "RAY_AUTH_TOKEN, and set RAY_AUTH_MODE=token"
)


def connect_ray(address: str | None, workers: int | None = None) -> None:
    """``ray.init`` for :func:`run_jobs`: a new local instance, or the cluster at ``address``.

    Workers get the driver's ``sys.path`` as ``PYTHONPATH`` (job functions import by name).
    For a cluster, token authentication is switched on when ``RAY_AUTH_MODE`` is unset and a
    token is available here (Ray itself does so only for ``address="auto"``); a cluster that
    cannot be joined is a ConfigError naming ``address`` and what to set.
    """
    import ray

    env = {"PYTHONPATH": os.pathsep.join(p for p in _python_path() if p)}
    if address is None:
        ray.init(num_cpus=workers or os.cpu_count(), runtime_env={"env_vars": env})
        return
    _token_auth_if_available()
    try:
        ray.init(address=address, runtime_env={"env_vars": env})
    except (ConnectionError, ray.exceptions.RayError, RuntimeError) as e:
        mode = os.environ.get("RAY_AUTH_MODE", "unset")
        raise ConfigError(
            "address",
            address,
            f"cannot join this Ray cluster ({type(e).__name__}: {str(e)[:300]}; "
            f"RAY_AUTH_MODE is {mode}); is it running? {AUTH_HELP}",
        ) from e


def _token_auth_if_available() -> None:
    """RAY_AUTH_MODE=token for this process when it is unset and a token is available."""
    if os.environ.get("RAY_AUTH_MODE") is not None:
        return
    try:
        from ray._private.authentication.authentication_token_setup import (
            maybe_enable_token_auth_if_token_available,
        )
    except ImportError:  # a Ray without token authentication
        return
    maybe_enable_token_auth_if_token_available(warn_if_disabled=False)


def _ray_job(fn: str, config: dict[str, Any]) -> dict[str, Any]:
    _worker_init()
    return run_job(fn, config)


def _python_path() -> list[str]:
    return [os.path.abspath(p) for p in sys.path if p and os.path.isdir(p)]
