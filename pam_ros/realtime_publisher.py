"""Publishing off a loop thread: the loop hands a record over and never waits (realtime_tools' idea).

`RealtimePublisher.put` costs the loop one queue append; a thread of its own takes the records in
order and runs `publish(record)` (build the messages, `Publisher.publish`), so neither building
messages nor a middleware write that blocks (a reliable reader that is behind) ever delays a tick.
When the publisher thread falls more than `capacity` records behind, new records are dropped and
counted (`dropped`), never queued without bound; `stop` publishes what is queued, then ends.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")
_STOP = object()


class RealtimePublisher(Generic[T]):
    """A bounded hand-over from one thread (the loop) to a publishing thread."""

    def __init__(self, publish: Callable[[T], None], capacity: int, name: str = "publisher") -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self._publish = publish
        self.capacity = capacity
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.dropped = 0  # records refused because the queue was full
        self.published = 0
        self.errors: list[BaseException] = []  # the first few exceptions of `publish` (it goes on)
        self.most_behind = 0  # the deepest the queue has been
        self.cpu_s = 0.0  # CPU time of the publishing thread so far (time.thread_time)
        self.on_start: Callable[[], None] | None = None  # run first on the publishing thread

    def start(self) -> None:
        self._thread.start()

    def put(self, record: T) -> bool:
        """Hand `record` over; False (and counted) when the queue is full. Never blocks."""
        depth = self._queue.qsize()
        if depth >= self.capacity:
            self.dropped += 1
            return False
        self.most_behind = max(self.most_behind, depth + 1)
        self._queue.put(record)
        return True

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Publish what is queued, then end the thread; False if it did not end within `timeout_s`."""
        if not self._thread.is_alive():
            return True
        self._queue.put(_STOP)
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        if self.on_start is not None:
            self.on_start()
        while True:
            record = self._queue.get()
            if record is _STOP:
                return
            try:
                self._publish(record)  # type: ignore[arg-type]  # not the stop marker: checked above
                self.published += 1
                self.cpu_s = time.thread_time()
            except Exception as err:
                if len(self.errors) < 10:
                    self.errors.append(err)
