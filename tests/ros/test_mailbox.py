"""The latest-wins mailbox, without ROS: replacement, counters, numbering, closing."""

import json
import threading

from pairgs_ros.ros.envelope import open_envelope
from pairgs_ros.ros.mailbox import RAW_CHARS, RECENT, Mailbox


def _mailbox():
    notices = []
    return Mailbox(notices.append), notices


def _request(text, request_id=None):
    return open_envelope(text if request_id is None else json.dumps({"text": text, "id": request_id}))


RED, MUG = _request("red ball"), _request("green mug")


def test_a_newer_query_replaces_one_not_taken():
    mailbox, notices = _mailbox()
    mailbox.put(RED, 1.0)
    mailbox.put(MUG, 2.0)
    assert mailbox.take() == (MUG, 2.0)
    assert notices == [{"last_query": {"superseded": True, "raw": "red ball", "seq": 1,
                                       "error": "superseded by a newer query before it was answered"},
                        "queries_dropped": 1, "recent": []}]
    assert mailbox.counters == {"answered": 0, "dropped": 1, "refused": 0, "failed": 0}


def test_a_query_taken_is_not_superseded():
    mailbox, notices = _mailbox()
    mailbox.put(RED, 1.0)
    assert mailbox.take() == (RED, 1.0)
    mailbox.put(MUG, 2.0)
    assert notices == [] and mailbox.take() == (MUG, 2.0)


def test_notices_are_numbered_and_counted_in_order():
    mailbox, notices = _mailbox()
    mailbox.record({"points": 3}, RED, "answered")
    mailbox.refuse(_request("book"), "the node is inactive")
    mailbox.record({"cleared": True})
    mailbox.record({"error": "query is empty"}, _request(" "), "failed")
    assert [n["last_query"]["seq"] for n in notices] == [1, 2, 3, 4] and mailbox.seq == 4
    assert notices[0] == {"last_query": {"points": 3, "raw": "red ball", "seq": 1}, "queries_answered": 1,
                          "recent": []}
    assert notices[1] == {"last_query": {"error": "the node is inactive", "refused": True, "raw": "book", "seq": 2},
                          "queries_refused": 1, "recent": []}
    assert notices[2] == {"last_query": {"cleared": True, "seq": 3}, "recent": []}  # counted as nothing, no raw
    assert notices[3]["queries_failed"] == 1
    assert mailbox.counters == {"answered": 1, "dropped": 0, "refused": 1, "failed": 1}


def test_every_request_with_an_id_is_reported_by_it():
    """A burst: each request's outcome, by id, in every later notice (none silent)."""
    mailbox, notices = _mailbox()
    for number in range(5):
        mailbox.put(_request("red ball", f"req-{number}"), float(number))
    request, _ = mailbox.take()
    mailbox.record({"points": 3}, request, "answered")
    mailbox.refuse(_request("book", 7), "the node is inactive")
    mailbox.record({"error": "query is empty"}, _request(" ", "blank"), "failed")
    assert [n["last_query"]["id"] for n in notices] == ["req-0", "req-1", "req-2", "req-3", "req-4", 7, "blank"]
    assert [(r["id"], r["outcome"]) for r in notices[-1]["recent"]] == [
        ("req-0", "superseded"), ("req-1", "superseded"), ("req-2", "superseded"), ("req-3", "superseded"),
        ("req-4", "answered"), (7, "refused"), ("blank", "failed")]
    assert [r["seq"] for r in notices[-1]["recent"]] == list(range(1, 8))


def test_recent_keeps_the_last_outcomes():
    mailbox, notices = _mailbox()
    for number in range(RECENT + 3):
        mailbox.refuse(_request("book", number), "not configured")
    recent = notices[-1]["recent"]
    assert len(recent) == RECENT and recent[0]["id"] == 3 and recent[-1]["id"] == RECENT + 2


def test_raw_is_cut_to_its_first_characters():
    mailbox, notices = _mailbox()
    mailbox.refuse(_request("x" * 5000), "not configured")
    assert notices[0]["last_query"]["raw"] == "x" * RAW_CHARS


def test_take_waits_for_a_query_and_close_ends_it():
    mailbox, _ = _mailbox()
    taken = []
    reader = threading.Thread(target=lambda: taken.extend([mailbox.take(), mailbox.take()]))
    reader.start()
    mailbox.put(RED, 1.0)
    done = threading.Event()
    threading.Thread(target=lambda: (reader.join(), done.set())).start()
    assert not done.wait(0.2)  # waiting for the second query
    mailbox.close()
    reader.join(timeout=10)
    assert not reader.is_alive() and taken == [(RED, 1.0), None]
    mailbox.put(_request("book"), 2.0)
    assert mailbox.take() is None  # closed for good, even with a query left
