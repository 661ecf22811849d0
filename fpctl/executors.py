"""Independent jobs on this machine's cores or on a Ray cluster, with results as they finish.

The experiments (``fpctl compare``, ``fpctl sweep``) cut their work into jobs,
plain picklable data handed to a module-level function; :func:`run` runs them
in this process, in a pool of spawned processes (``local``), or as Ray tasks
(``ray``), and reports each result as it arrives. :func:`run_cached` does it for
jobs that each keep their result in a file (``fpctl sweep``, ``fpctl robustness``):
a job whose file holds its own result is not run again.

>>> from fpctl.executors import run
>>> got = {}
>>> run(abs, [-1, -2, 3], lambda i, r: got.update({i: r}), workers=1)
>>> got
{0: 1, 1: 2, 2: 3}
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, TypeVar

from fpctl._io import finished_result, write_result
from fpctl.errors import FpctlError

__all__ = ["EXECUTORS", "CachedJob", "ExecutorError", "run", "run_cached"]

EXECUTORS = ("local", "ray")
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class ExecutorError(FpctlError, ValueError):
    """An executor is unknown, not installed, or cannot be reached."""


def run(fn: Callable[[Any], Any], jobs: Sequence[Any], done: Callable[[int, Any], None], executor: str = "local",
        *, workers: int | None = None, address: str | None = None) -> None:
    """Call ``fn(job)`` for every job; ``done(index, result)`` as each finishes (in any order).

    Parameters
    ----------
    executor : {"local", "ray"}
        ``local``: a pool of ``workers`` spawned processes (default: the number of
        CPU cores; 1 runs in this process, in order). ``ray``: one Ray task per job
        (1 CPU each) on the cluster at ``address`` (default: a local Ray instance
        of ``workers`` CPUs); a Ray instance started here is shut down after.

    Raises
    ------
    ExecutorError
        An unknown executor, Ray missing, or a cluster that cannot be reached.
    """
    if executor not in EXECUTORS:
        raise ExecutorError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if not jobs:
        return
    if executor == "local":
        _run_local(fn, jobs, done, workers)
    else:
        _run_ray(fn, jobs, done, workers, address)


class CachedJob(Protocol):
    """A job that keeps its result in a file: :func:`run_cached`'s items."""

    @property
    def path(self) -> Path:
        """Its result's JSON file."""

    def key(self) -> dict[str, Any]:
        """What the result at :attr:`path` must hold as its ``"job"`` to be this job's (plain JSON data)."""


J = TypeVar("J", bound=CachedJob)


def run_cached(jobs: Sequence[J], run_unit: Callable[[list[J]], list[dict[str, Any]]], executor: str = "local", *,
               workers: int | None = None, address: str | None = None,
               on_done: Callable[[J, dict[str, Any]], None] | None = None,
               units: Callable[[list[J]], list[list[int]]] | None = None,
               normalise: Callable[[dict[str, Any]], dict[str, Any]] = dict) -> list[dict[str, Any]]:
    """Run the jobs that have no result yet; every job's result, in order.

    A job whose :attr:`~CachedJob.path` holds a result made by this very job
    (its ``"job"`` equal to :meth:`~CachedJob.key`, both through ``normalise``)
    is not run: that result is reported and returned. The others run in units,
    ``run_unit(unit)`` in a worker (:func:`run`) returning the unit's results in
    order; each is written to its job's file here, atomically, as its unit
    finishes (also where a Ray worker's file system is not this one), so a run cut
    short keeps what it finished.

    Parameters
    ----------
    run_unit : callable
        A module-level function (it is sent to worker processes) of a list of jobs.
    executor, workers, address
        As for :func:`run`.
    on_done : callable, optional
        Called with each job and its result, the reused ones first (progress display).
    units : callable, optional
        The jobs to run (a list) -> the units they run in, as lists of their
        indices, in the order they start. Default: each job alone, in order.
    normalise : callable, optional
        Applied to both keys before they are compared (to fill in the defaults of
        fields added since a result was written).
    """
    results: dict[int, dict[str, Any]] = {}
    todo = []
    for i, job in enumerate(jobs):
        old = finished_result(job.path, job.key(), normalise)
        if old is None:
            todo.append(i)
            continue
        results[i] = old
        if on_done:
            on_done(job, old)
    pending = [jobs[i] for i in todo]
    groups = units(pending) if units else [[k] for k in range(len(pending))]

    def unit_done(u: int, unit_results: list[dict[str, Any]]) -> None:
        for k, result in zip(groups[u], unit_results):
            i = todo[k]
            write_result(jobs[i].path, result)
            results[i] = result
            if on_done:
                on_done(jobs[i], result)

    run(run_unit, [[pending[k] for k in group] for group in groups], unit_done, executor, workers=workers,
        address=address)
    return [results[i] for i in range(len(jobs))]


def _run_local(fn: Callable[[Any], Any], jobs: Sequence[Any], done: Callable[[int, Any], None],
               workers: int | None) -> None:
    n = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    if n == 1:
        for i, job in enumerate(jobs):
            done(i, fn(job))
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # One thread per worker process: n processes of several BLAS / torch threads each fight over the cores
    # (measured: two workers' SAC episodes 1.9x slower). Spawned children inherit the environment; with
    # PYTHONSAFEPATH their interpreter does not put the current folder on sys.path before it runs
    # multiprocessing's bootstrap (a folder holding a multiprocessing.py or ctypes.py runs nothing).
    saved = {k: os.environ.get(k) for k in (*_THREAD_VARIABLES, "PYTHONSAFEPATH")}
    os.environ.update({k: "1" for k in (*_THREAD_VARIABLES, "PYTHONSAFEPATH")})
    try:
        pool = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=_worker_start,
                                   initargs=(os.getpid(),))
        try:
            futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
        except BaseException:  # an error, Ctrl-C or SIGTERM here: the workers go with it, now
            _stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _worker_start(parent: int) -> None:
    """A pool worker's start: Ctrl-C is the parent's to handle (it stops the pool), and the worker exits
    within a fraction of a second of its parent's death, however the parent died."""
    import signal
    import threading
    import time

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, name="fpctl-parent-watch", daemon=True).start()


def _stop_workers(pool: Any) -> None:
    """Kill the pool's worker processes (the standard library's executor has no public way before 3.14).

    multiprocessing's resource tracker exits by itself once this process and the workers are gone (its pipe
    closes); stopping it here would unlink the semaphores this process still holds."""
    kill = getattr(pool, "kill_workers", None)
    if callable(kill):
        kill()
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, ValueError):
            pass
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.join(timeout=1)


def _run_ray(fn: Callable[[Any], Any], jobs: Sequence[Any], done: Callable[[int, Any], None],
             workers: int | None, address: str | None) -> None:
    try:
        import ray
    except ImportError:
        raise ExecutorError("--executor ray needs Ray: pip install 'fpctl[ray]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        elif workers:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise ExecutorError(f"--executor ray: cannot start or reach {where}: {exc}") from None
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = {remote.remote(job): i for i, job in enumerate(jobs)}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                done(refs.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()
