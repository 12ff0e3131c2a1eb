"""The node's build thread: one build at a time, in a daemon thread, cancellable.

The thread is the library's ``in_thread`` (a daemon: a build must never hold up the process once
it has been told to stop); a build stops at its next view, level or stage once its cancel event
is set (pairgs_ros.pipeline).
"""

from __future__ import annotations

import concurrent.futures
import threading
from concurrent.futures import Future
from typing import Any, Callable, Optional

from ..answer import in_thread


class BuildThread:
    """Runs ``function(cancel)`` in a thread of its own, one at a time."""

    def __init__(self, name: str = "pairgs-build"):
        self._name = name
        self._lock = threading.Lock()
        self._future: Optional[Future] = None
        self._cancel = threading.Event()

    @property
    def running(self) -> bool:
        return self._future is not None and not self._future.done()

    def start(self, function: Callable[[threading.Event], Any]) -> Optional[Future]:
        """The future of ``function(cancel)``, started now; None when a build runs already."""
        with self._lock:
            if self.running:
                return None
            cancel = threading.Event()
            self._future, self._cancel = in_thread(lambda: function(cancel), self._name), cancel
            return self._future

    def cancel(self, wait: float) -> None:
        """Cancel the running build, if any, and wait up to ``wait`` seconds for it to stop."""
        future = self._future
        if future is None or future.done():
            return
        self._cancel.set()
        concurrent.futures.wait([future], timeout=wait)
