"""The latest-wins query mailbox: one slot, its counters and the sequence number of each notice.

Queries arrive faster than they can be answered (a GUI sending as the user types, a flood); a
robot wants the answer to the newest, so a query not yet taken is replaced by the next one and
gets a ``superseded`` notice. Every notice (answered, superseded, refused, failed, a clear)
is numbered with ``seq`` so that a client sees each one once, and handed to ``notify`` under
the mailbox's lock: notices reach ``~/status`` in the order of their numbers. The outcomes of
the last RECENT requests that carried an id travel with every notice, so that a client that
missed notices of a burst (``~/status`` keeps only the latest) still finds its own. No ROS here.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Callable, Dict, Optional, Tuple

from .envelope import Envelope

#: What each counter counts: queries answered, superseded before they were answered, refused
#: (the node could not answer then), failed (a bad request, or an error answering it).
COUNTS = ("answered", "dropped", "refused", "failed")
#: A notice echoes at most this many characters of the request as sent.
RAW_CHARS = 200
#: How many outcomes of requests with an id every notice carries (``recent``).
RECENT = 256
#: The outcome a count stands for, in ``recent``.
_OUTCOMES = {"answered": "answered", "dropped": "superseded", "refused": "refused", "failed": "failed"}


class Mailbox:
    """One slot for the next query, taken by the answering thread.

    Parameters
    ----------
    notify : callable(fields: dict)
        Receives ``{"last_query": notice, "queries_<count>": n, "recent": [...]}`` for every
        notice, ``notice`` carrying its ``seq`` (and the request's ``raw``, its first RAW_CHARS
        characters, and ``id``); ``recent`` lists ``{"id", "seq", "outcome"}`` of the last RECENT
        requests with an id, oldest first.
    """

    def __init__(self, notify: Callable[[Dict[str, Any]], None]):
        self._notify = notify
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._slot: Optional[Tuple[Envelope, float]] = None
        self._closed = False
        self.seq = 0
        self.counters = dict.fromkeys(COUNTS, 0)
        self._recent: deque = deque(maxlen=RECENT)

    def put(self, request: Envelope, received: float) -> None:
        """Leave ``request`` (received at ``received``, perf_counter seconds); the one it
        replaces, if any, is noticed as superseded."""
        with self._lock:
            previous, self._slot = self._slot, (request, received)
            if previous is not None:
                self._record({"superseded": True, "error": "superseded by a newer query before it was answered"},
                             previous[0], "dropped")
            self._ready.notify()

    def take(self) -> Optional[Tuple[Envelope, float]]:
        """The next (request, received), waiting for one; None once closed."""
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

    def record(self, notice: Dict[str, Any], request: Optional[Envelope] = None, count: Optional[str] = None) -> None:
        """Notify ``notice`` (about ``request`` when given) under the next number, counted as ``count``."""
        with self._lock:
            self._record(notice, request, count)

    def refuse(self, request: Envelope, reason: str) -> None:
        """Notice a query that cannot be answered now, and why."""
        self.record({"error": reason, "refused": True}, request, "refused")

    def _record(self, notice: Dict[str, Any], request: Optional[Envelope], count: Optional[str]) -> None:
        self.seq += 1
        about = {} if request is None else {"raw": request.raw[:RAW_CHARS],
                                            **({} if request.id is None else {"id": request.id})}
        fields = {"last_query": {**notice, **about, "seq": self.seq}}
        if count is not None:
            self.counters[count] += 1
            fields[f"queries_{count}"] = self.counters[count]
            if request is not None and request.id is not None:
                self._recent.append({"id": request.id, "seq": self.seq, "outcome": _OUTCOMES[count]})
        fields["recent"] = list(self._recent)
        self._notify(fields)
