"""What a ``~/query`` message carries besides the request: the client's ``id`` and ``stamp``,
and ``texts``, several queries answered together.

A robot stack matches an answer with its request: a JSON query may carry ``id`` (a string or
an integer, echoed in every notice about it) and ``stamp`` (``{"sec": S, "nanosec": N}``, the
header stamp of every output of its answer). Both are taken off here, when the message is
received, so that a request superseded in the mailbox is reported by its id too; the rest goes
to the answer path as sent. ``{"texts": ["mug", "tray"], ...}`` is one request of several texts:
each is answered with the request's other fields, and the answers are published together
(:mod:`.combined`). No ROS here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Optional, Tuple, Union

#: An id longer than this is refused (it is echoed in every notice).
MAX_ID_CHARS = 200
#: At most this many texts in one request.
MAX_TEXTS = 16
_INT32 = 2 ** 31


@dataclass(frozen=True)
class Envelope:
    """One ``~/query`` message, opened.

    Attributes
    ----------
    raw : the message as sent
    query : what the answer path answers (``raw`` without ``id`` and ``stamp``)
    id : the client's id, or None
    stamp : (sec, nanosec) the client asked for, or None (the node's time is used)
    error : why ``id``, ``stamp`` or ``texts`` cannot be used (the request is then answered as failed)
    texts : for a ``texts`` request, what the answer path answers for each text; else empty
    """

    raw: str
    query: str
    id: Union[str, int, None] = None
    stamp: Optional[Tuple[int, int]] = None
    error: Optional[str] = None
    texts: Tuple[str, ...] = ()


def open_envelope(raw: str) -> Envelope:
    """``raw`` opened: a JSON object loses its ``id`` and ``stamp`` (and ``texts`` become one
    query each); anything else (plain text, invalid JSON) is left whole for the answer path,
    which says what is wrong with it."""
    if not raw.lstrip().startswith("{"):
        return Envelope(raw, raw)
    try:
        request = json.loads(raw)
    except (ValueError, RecursionError):
        return Envelope(raw, raw)
    if not isinstance(request, dict) or not ({"id", "stamp", "texts"} & set(request)):
        return Envelope(raw, raw)
    request_id, stamp = request.pop("id", None), request.pop("stamp", None)
    texts = request.pop("texts", None)
    query = json.dumps(request)
    try:
        return Envelope(raw, query, _check_id(request_id), _check_stamp(stamp),
                        texts=_split_texts(texts, request))
    except ValueError as exc:
        valid_id = request_id if _valid_id(request_id) else None
        return Envelope(raw, query, valid_id, error=str(exc))


def _split_texts(texts, request: dict) -> Tuple[str, ...]:
    """One query per text of ``texts`` (None: not a texts request), each with ``request``'s fields."""
    if texts is None:
        return ()
    if "text" in request:
        raise ValueError('a query has "text" or "texts", not both')
    if not (isinstance(texts, list) and 1 <= len(texts) <= MAX_TEXTS and all(isinstance(t, str) for t in texts)):
        raise ValueError(f"query texts must be a list of 1 to {MAX_TEXTS} strings, got {json.dumps(texts)[:60]}")
    return tuple(json.dumps({**request, "text": text}) for text in texts)


def _valid_id(value) -> bool:
    if isinstance(value, str):
        return len(value) <= MAX_ID_CHARS
    return isinstance(value, int) and not isinstance(value, bool)


def _check_id(value):
    if value is not None and not _valid_id(value):
        raise ValueError(f"query id must be a string of at most {MAX_ID_CHARS} characters or an integer, "
                         f"got {str(value)[:40]!r}")
    return value


def _check_stamp(value) -> Optional[Tuple[int, int]]:
    """(sec, nanosec) of a builtin_interfaces/Time given as ``{"sec": S, "nanosec": N}``."""
    if value is None:
        return None
    if isinstance(value, dict) and set(value) == {"sec", "nanosec"}:
        sec, nanosec = value["sec"], value["nanosec"]
        if all(isinstance(v, int) and not isinstance(v, bool) for v in (sec, nanosec)) \
                and -_INT32 <= sec < _INT32 and 0 <= nanosec < 10 ** 9:
            return sec, nanosec
    raise ValueError(f'query stamp must be {{"sec": S, "nanosec": N}} with integer S and 0 <= N < 1e9, '
                     f"got {json.dumps(value)[:60]}")
