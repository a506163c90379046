"""Where evaluations run: in-process (a pool of forked workers over the cores), or on a
Dask cluster (``dask.distributed``), behind one ``map``.

Every caller (``vabh robust``, ``optimize``, ``study``) hands a module-level function
and a list of picklable jobs; results come back in the jobs' order, so a run's numbers
do not depend on where or in what order the jobs ran. On Dask, a worker lost mid-run
costs nothing but time: the scheduler reruns its tasks elsewhere (``retries`` covers a
task that itself fails with the worker). A worker needs vabh installed, the same
version as the client (``pip install -e .`` of the repository, or its wheel).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from typing import Any

from tqdm import tqdm

from .errors import VabhError

CONNECT_TIMEOUT_S = 5.0


class SchedulerError(VabhError):
    """A Dask scheduler cannot be reached, or a run on it failed."""


class Local:
    """A pool of ``workers`` forked processes (1: in this process)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any], *, desc: str = "",
            unit_scale: int = 1, progress: bool = True) -> list[Any]:
        bar = tqdm(total=len(jobs) * unit_scale, desc=desc, disable=not progress, leave=False)
        out = []
        if self.workers <= 1 or len(jobs) <= 1:
            for j in jobs:
                out.append(fn(j))
                bar.update(unit_scale)
        else:
            with mp.get_context("fork").Pool(min(self.workers, len(jobs))) as pool:
                for r in pool.imap(fn, jobs):
                    out.append(r)
                    bar.update(unit_scale)
        bar.close()
        return out

    def describe(self) -> str:
        return f"in-process, {self.workers} worker(s)"


class Dask:
    """A ``dask.distributed`` cluster at ``address`` (``tcp://host:port``)."""

    def __init__(self, address: str, *, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a dependency of vabh
            raise SchedulerError("--scheduler needs dask.distributed installed") from exc
        self.address = address
        try:
            self.client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"--scheduler {address}: not reachable within {timeout_s:g} s "
                                 f"({type(exc).__name__}: {exc})") from None

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any], *, desc: str = "",
            unit_scale: int = 1, progress: bool = True) -> list[Any]:
        from distributed import as_completed

        futures = self.client.map(fn, list(jobs), pure=False, retries=2)
        bar = tqdm(total=len(jobs) * unit_scale, desc=desc, disable=not progress, leave=False)
        try:
            for _ in as_completed(futures):
                bar.update(unit_scale)
            return self.client.gather(futures)
        except Exception as exc:
            raise SchedulerError(f"the run on {self.address} failed: {exc}") from exc
        finally:
            bar.close()

    def describe(self) -> str:
        n = len(self.client.scheduler_info().get("workers", {}))
        return f"Dask at {self.address}, {n} worker(s)"

    def close(self) -> None:
        self.client.close()


def local(workers: int | None = None) -> Local:
    return Local(workers)


def executor(scheduler: str | None = None, workers: int | None = None) -> Local | Dask:
    """The Dask cluster at ``scheduler`` if given, else the in-process pool."""
    return Dask(scheduler) if scheduler else Local(workers)
