"""The latest-wins query mailbox: one slot, its counters and the sequence number of each notice.

Queries arrive faster than they can be answered (a GUI sending as the user types, a flood); a
robot wants the answer to the newest, so a query not yet taken is replaced by the next one and
gets a ``superseded`` notice. Every notice (answered, superseded, refused, an error, a clear)
is numbered with ``seq`` so that a client sees each one once, and handed to ``notify`` under
the mailbox's lock: notices reach ``~/status`` in the order of their numbers. No ROS here.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Dict, Optional, Tuple

#: What each counter counts: queries answered, superseded before they were answered, refused.
COUNTS = ("answered", "dropped", "refused")
#: A notice echoes at most this many characters of the request as sent.
RAW_CHARS = 200


class Mailbox:
    """One slot for the next query, taken by the answering thread.

    Parameters
    ----------
    notify : callable(fields: dict)
        Receives ``{"last_query": notice, "queries_<count>": n}`` for every notice, ``notice``
        carrying its ``seq`` (and ``raw``, the request's first RAW_CHARS characters).
    """

    def __init__(self, notify: Callable[[Dict[str, Any]], None]):
        self._notify = notify
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._slot: Optional[Tuple[str, float]] = None
        self._closed = False
        self.seq = 0
        self.counters = dict.fromkeys(COUNTS, 0)

    def put(self, raw: str, received: float) -> None:
        """Leave the query ``raw`` (received at ``received``, perf_counter seconds); the one it
        replaces, if any, is noticed as superseded."""
        with self._lock:
            previous, self._slot = self._slot, (raw, received)
            if previous is not None:
                self._record({"superseded": True, "error": "superseded by a newer query before it was answered"},
                             previous[0], "dropped")
            self._ready.notify()

    def take(self) -> Optional[Tuple[str, float]]:
        """The next (raw, received), waiting for one; None once closed."""
        with self._lock:
            while self._slot is None and not self._closed:
                self._ready.wait()
            if self._closed:
                return None
            taken, self._slot = self._slot, None
            return taken

    def close(self) -> None:
        """Wake the answering thread for good: ``take`` returns None from now on."""
        with self._lock:
            self._closed = True
            self._ready.notify_all()

    def record(self, notice: Dict[str, Any], raw: Optional[str] = None, count: Optional[str] = None) -> None:
        """Notify ``notice`` (with ``raw`` when given) under the next number, counted as ``count``."""
        with self._lock:
            self._record(notice, raw, count)

    def refuse(self, raw: str, reason: str) -> None:
        """Notice a query that cannot be answered now, and why."""
        self.record({"error": reason, "refused": True}, raw, "refused")

    def _record(self, notice: Dict[str, Any], raw: Optional[str], count: Optional[str]) -> None:
        self.seq += 1
        fields = {"last_query": {**notice, **({} if raw is None else {"raw": raw[:RAW_CHARS]}), "seq": self.seq}}
        if count is not None:
            self.counters[count] += 1
            fields[f"queries_{count}"] = self.counters[count]
        self._notify(fields)
