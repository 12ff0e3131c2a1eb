"""From ``~/query`` to the outputs: the mailbox, the answering thread and what it publishes.

A query is opened (its ``id`` and ``stamp``, :mod:`.envelope`), refused at once when the node
cannot answer (the reason comes from the status board's state), else left in the latest-wins
mailbox; one thread takes each, answers it with the served scene (``LoadedScene.answer``),
publishes the outputs of :mod:`.outputs` under the request's stamp (the node's time without
one) and then the ``last_query`` notice on ``~/status``: a client that sees the notice finds
the clouds of its stamp. A request of several ``texts`` is answered text by text and published
as one answer (:mod:`.combined`). A request that fails gets every output's empty message under
its stamp, so that a consumer waiting on ``~/target`` returns.
"""

from __future__ import annotations

import threading
import time
import traceback
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from builtin_interfaces.msg import Time
from std_msgs.msg import Header, String

from ..errors import PairGSError
from .combined import CombinedAnswer
from .envelope import Envelope, open_envelope
from .mailbox import Mailbox
from .outputs import publish_answer, publish_empty
from .status import StatusBoard


class Answering:
    """The answering side of a node.

    Parameters
    ----------
    status : the node's StatusBoard (what is served, whether queries are answered now)
    settings : callable() -> QuerySettings, read once per answer
    now : callable() -> builtin_interfaces/Time, the stamp of an answer's messages
    logger : the node's logger
    """

    def __init__(self, status: StatusBoard, settings: Callable[[], Any], now: Callable[[], Any], logger):
        self.status = status
        self.mailbox = Mailbox(status.record)
        self.lock = threading.Lock()  # held while answering: deactivation waits for it
        self.publishers: Dict[str, Any] = {}  # topic -> lifecycle publisher, while configured
        #: (text, (K,) int64 scene-file indices of its selection) of the last answer: what the
        #: scene edits (:mod:`.editing`) act on
        self.last_target: Optional[Tuple[str, np.ndarray]] = None
        self._settings, self._now, self._logger = settings, now, logger
        self._thread = threading.Thread(target=self._loop, name="pairgs-answers", daemon=True)
        self._thread.start()

    def receive(self, message: String) -> None:
        """A ``~/query`` message: refused now, or left for the answering thread."""
        received = time.perf_counter()
        request = open_envelope(message.data)
        reason = self.status.refusal()
        if reason is None:
            self.mailbox.put(request, received)
        else:
            self.mailbox.refuse(request, reason)

    def clear(self) -> None:
        """Publish every output's empty message and a ``cleared`` notice."""
        with self.lock:
            header = Header(frame_id=self._settings().frame_id, stamp=self._now())
            self.publish_empty(header)
            self.mailbox.record({"cleared": True, "points": 0, "stamp": [header.stamp.sec, header.stamp.nanosec]})

    def publish_empty(self, header: Header) -> None:
        """Every output's empty message (the caller holds ``lock``)."""
        publish_empty(self.publishers, header)

    def close(self, timeout: float = 0.5) -> None:
        """Stop answering (the answer under way, if any, is finished within ``timeout``)."""
        self.mailbox.close()
        self._thread.join(timeout=timeout)

    def _loop(self) -> None:
        while (taken := self.mailbox.take()) is not None:
            request, received = taken
            with self.lock:
                reason = self.status.refusal()  # deactivated since it was received?
                if reason is not None:
                    self.mailbox.refuse(request, reason)
                    continue
                try:
                    self._answer(request, received)
                except Exception as exc:  # a bug must not end the answering thread
                    self._logger.error(traceback.format_exc())
                    self._fail(request, f"{type(exc).__name__}: {exc}")

    def _header(self, request: Envelope, frame_id: str) -> Header:
        stamp = self._now() if request.stamp is None else Time(sec=request.stamp[0], nanosec=request.stamp[1])
        return Header(frame_id=frame_id, stamp=stamp)

    def _answer(self, request: Envelope, received: float) -> None:
        if request.error is not None:
            self._fail(request, request.error)
            return
        settings, loaded = self._settings(), self.status.state.loaded
        try:
            answers = [loaded.answer(query, settings.answer) for query in request.texts or (request.query,)]
        except PairGSError as exc:
            self._fail(request, str(exc))
            return
        if request.texts:
            answer = CombinedAnswer(answers, loaded.frame_points(settings.answer.sim3))
        else:
            answer = answers[0]
        header = self._header(request, settings.frame_id)
        publish_answer(self.publishers, answer, header, settings.publish)
        self.last_target = (", ".join(part.request.text for part in answers), loaded.original[answer.claimed])
        self.mailbox.record({**answer.to_dict(), "latency_ms": round(1000 * (time.perf_counter() - received), 2),
                             "stamp": [header.stamp.sec, header.stamp.nanosec]}, request, "answered")

    def _fail(self, request: Envelope, error: str) -> None:
        """Every output's empty message under the request's stamp, then the failure's notice
        (there is no last target to edit after it)."""
        self._logger.warning(f"query failed: {error}")
        self.last_target = None
        header = self._header(request, self._settings().frame_id)
        try:
            publish_empty(self.publishers, header)
        finally:
            self.mailbox.record({"error": error, "stamp": [header.stamp.sec, header.stamp.nanosec]}, request, "failed")
