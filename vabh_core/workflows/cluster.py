"""Where evaluations run: in-process (a pool of forked workers over the cores), or on a
Dask cluster (``dask.distributed``), behind one ``map``.

Every caller (``vabh robust``, ``optimize``, ``study``) hands a module-level function
and a list of picklable jobs, and optionally one ``shared`` object every job needs
(a problem's precomputed plant responses): it is handed over once, not per job (forked
into the local workers; scattered to every Dask worker). Results come back in the jobs'
order, so a run's numbers do not depend on where or in what order the jobs ran. On
Dask, a worker lost mid-run costs nothing but time: the scheduler reruns its tasks
elsewhere (``retries`` covers a task that itself fails with the worker). A worker
needs vabh installed, the same version as the client (``pip install -e .`` of the
repository, or its wheel).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from tqdm import tqdm

from ..errors import VabhError

CONNECT_TIMEOUT_S = 5.0


class SchedulerError(VabhError):
    """A Dask scheduler cannot be reached, or a run on it failed."""


_WORKER: tuple[Callable[..., Any], Any] | None = None  # (fn, shared) in each worker


def _worker_call(job: Any) -> Any:
    assert _WORKER is not None
    fn, shared = _WORKER
    return fn(job) if shared is None else fn(shared, job)


def _worker_init(fn: Callable[..., Any], shared: Any) -> None:
    import signal

    from threadpoolctl import threadpool_limits

    global _WORKER
    _WORKER = (fn, shared)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    threadpool_limits(1)  # workers x BLAS threads > cores ran 4x slower here


def start_method() -> str:
    """``fork`` from a process with no other thread and no ROS (fast: the workers inherit
    the problem); else ``forkserver``. Forking a process whose DDS or other threads hold a
    lock leaves the child waiting on it forever (seen: a pool forked from a test worker that
    had run a ROS test)."""
    import threading

    return "fork" if threading.active_count() == 1 and "rclpy" not in sys.modules \
        else "forkserver"


class Local:
    """A pool of ``workers`` processes (1: in this process), kept for the maps that share
    the same function and ``shared`` object (an optimization's generations); ``close``
    ends it."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self._pool: Any = None
        self._key: tuple[Any, int] | None = None

    def _pool_for(self, fn: Callable[..., Any], shared: Any, n_jobs: int) -> Any:
        key = (fn, id(shared))
        if self._pool is None or self._key != key:
            self.close()
            ctx = mp.get_context(start_method())
            self._pool = ctx.Pool(min(self.workers, max(2, n_jobs)), initializer=_worker_init,
                                  initargs=(fn, shared))
            self._key = key
        return self._pool

    def map(self, fn: Callable[..., Any], jobs: Sequence[Any], *, shared: Any = None,
            desc: str = "", unit_scale: int = 1, progress: bool = True) -> list[Any]:
        """``fn(job)`` (``fn(shared, job)`` with ``shared``) for every job, in order."""
        bar = tqdm(total=len(jobs) * unit_scale, desc=desc, disable=not progress, leave=False)
        out = []
        try:
            if self.workers <= 1 or len(jobs) <= 1:
                for j in jobs:
                    out.append(fn(j) if shared is None else fn(shared, j))
                    bar.update(unit_scale)
            else:
                for r in self._pool_for(fn, shared, len(jobs)).imap(_worker_call, jobs):
                    out.append(r)
                    bar.update(unit_scale)
        except BaseException:
            self.close()
            raise
        finally:
            bar.close()
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool, self._key = None, None

    def describe(self) -> str:
        return f"in-process, {self.workers} worker(s)"


class Dask:
    """A ``dask.distributed`` cluster at ``address`` (``tcp://host:port``)."""

    def __init__(self, address: str, *, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a dependency of vabh
            raise SchedulerError("a Dask scheduler needs dask.distributed installed") from exc
        self.address = address
        self._scattered: dict[int, tuple[Any, Any]] = {}  # id(shared): (shared, future)
        try:
            self.client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"Dask scheduler {address}: not reachable within {timeout_s:g} s "
                                 f"({type(exc).__name__}: {exc})") from None

    def map(self, fn: Callable[..., Any], jobs: Sequence[Any], *, shared: Any = None,
            desc: str = "", unit_scale: int = 1, progress: bool = True) -> list[Any]:
        """As :meth:`Local.map`; ``shared`` goes to every worker once (kept for later maps)."""
        if shared is None:
            futures = self.client.map(fn, list(jobs), pure=False, retries=2)
        else:
            if id(shared) not in self._scattered:
                self._scattered[id(shared)] = (shared, self.client.scatter(
                    shared, broadcast=True, hash=False))
            fut = self._scattered[id(shared)][1]
            futures = self.client.map(fn, [fut] * len(jobs), list(jobs), pure=False,
                                      retries=2)
        bar = tqdm(total=len(jobs) * unit_scale, desc=desc, disable=not progress, leave=False)
        out = []
        try:
            for f in futures:  # in the jobs' order (a worker lost: its tasks rerun)
                out.append(f.result())
                bar.update(unit_scale)
            return out
        except Exception as exc:
            raise SchedulerError(f"the run on {self.address} failed: {exc}") from exc
        finally:
            bar.close()

    def describe(self) -> str:
        if self.client.status != "running":  # closed: its scheduler can no longer be asked
            return f"Dask at {self.address}"
        n = len(self.client.scheduler_info().get("workers", {}))
        return f"Dask at {self.address}, {n} worker(s)"

    def close(self) -> None:
        self.client.close()


def local(workers: int | None = None) -> Local:
    return Local(workers)


def executor(scheduler: str | None = None, workers: int | None = None) -> Local | Dask:
    """The Dask cluster at ``scheduler`` if given, else the in-process pool."""
    return Dask(scheduler) if scheduler else Local(workers)
