"""Where campaign runs execute: this process (tests, debugging) or Dask distributed.

`DaskEngine` starts a `LocalCluster` of worker processes (one single-threaded worker per
core, by default) and stops it on `close()`, or connects to an existing scheduler
(`tcp://host:8786`). Runs are submitted with `retries`, and Dask reschedules the tasks of
a worker that dies, so a lost worker loses no rows. Both engines offer `submit` and
`as_completed`, so the campaign and the tuner do not care which one runs them.
"""

from __future__ import annotations

import collections
import concurrent.futures
import logging
import os
import warnings
from collections.abc import Callable, Iterable, Iterator
from typing import Any


class _Completed:
    """Done futures in submission order; `add` appends one (like distributed.as_completed)."""

    def __init__(self, futures: Iterable[Any]) -> None:
        self._queue = collections.deque(futures)

    def add(self, future: Any) -> None:
        self._queue.append(future)

    def __iter__(self) -> Iterator[Any]:
        while self._queue:
            yield self._queue.popleft()


class InProcessEngine:
    """Runs each submitted call at once, here; futures are already done."""

    name = "in-process"
    workers = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> concurrent.futures.Future:
        future: concurrent.futures.Future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args))
        except Exception as error:  # delivered through the future, as Dask does
            future.set_exception(error)
        return future

    def as_completed(self, futures: Iterable[Any]) -> _Completed:
        return _Completed(futures)

    def close(self) -> None:
        pass


class DaskEngine:
    """dask.distributed: a LocalCluster started here, or an existing scheduler."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, retries: int = 3) -> None:
        from distributed import Client, LocalCluster

        self.retries = retries
        self.cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="20s")
            self.name = f"dask scheduler {scheduler}"
        else:
            n = workers or os.cpu_count() or 1
            with warnings.catch_warnings():  # "port 8787 in use": its status page moves to a free port
                warnings.simplefilter("ignore", UserWarning)
                self.cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
            self.client = Client(self.cluster)
            self.name = f"dask LocalCluster ({n} worker processes)"
        self.workers = max(1, len(self.client.scheduler_info(n_workers=-1)["workers"]))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False, retries=self.retries)

    def as_completed(self, futures: Iterable[Any]) -> Any:
        from distributed import as_completed

        return as_completed(list(futures))

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_engine(kind: str, scheduler: str | None, workers: int | None) -> InProcessEngine | DaskEngine:
    """`inprocess`, or Dask (a LocalCluster unless `scheduler` is given)."""
    if kind == "inprocess":
        return InProcessEngine()
    return DaskEngine(scheduler, workers)
