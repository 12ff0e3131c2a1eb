"""The latest-wins mailbox, without ROS: replacement, counters, numbering, closing."""

import threading

from pairgs_ros.ros.mailbox import RAW_CHARS, Mailbox


def _mailbox():
    notices = []
    return Mailbox(notices.append), notices


def test_a_newer_query_replaces_one_not_taken():
    mailbox, notices = _mailbox()
    mailbox.put("red ball", 1.0)
    mailbox.put("green mug", 2.0)
    assert mailbox.take() == ("green mug", 2.0)
    assert notices == [{"last_query": {"superseded": True, "raw": "red ball", "seq": 1,
                                       "error": "superseded by a newer query before it was answered"},
                        "queries_dropped": 1}]
    assert mailbox.counters == {"answered": 0, "dropped": 1, "refused": 0}


def test_a_query_taken_is_not_superseded():
    mailbox, notices = _mailbox()
    mailbox.put("red ball", 1.0)
    assert mailbox.take() == ("red ball", 1.0)
    mailbox.put("green mug", 2.0)
    assert notices == [] and mailbox.take() == ("green mug", 2.0)


def test_notices_are_numbered_and_counted_in_order():
    mailbox, notices = _mailbox()
    mailbox.record({"points": 3}, "red ball", "answered")
    mailbox.refuse("book", "the node is inactive")
    mailbox.record({"cleared": True})
    mailbox.record({"error": "query is empty"}, " ")
    assert [n["last_query"]["seq"] for n in notices] == [1, 2, 3, 4] and mailbox.seq == 4
    assert notices[0] == {"last_query": {"points": 3, "raw": "red ball", "seq": 1}, "queries_answered": 1}
    assert notices[1] == {"last_query": {"error": "the node is inactive", "refused": True, "raw": "book", "seq": 2},
                          "queries_refused": 1}
    assert notices[2] == {"last_query": {"cleared": True, "seq": 3}}  # counted as nothing, no raw
    assert mailbox.counters == {"answered": 1, "dropped": 0, "refused": 1}


def test_raw_is_cut_to_its_first_characters():
    mailbox, notices = _mailbox()
    mailbox.refuse("x" * 5000, "not configured")
    assert notices[0]["last_query"]["raw"] == "x" * RAW_CHARS


def test_take_waits_for_a_query_and_close_ends_it():
    mailbox, _ = _mailbox()
    taken = []
    reader = threading.Thread(target=lambda: taken.extend([mailbox.take(), mailbox.take()]))
    reader.start()
    mailbox.put("red ball", 1.0)
    done = threading.Event()
    threading.Thread(target=lambda: (reader.join(), done.set())).start()
    assert not done.wait(0.2)  # waiting for the second query
    mailbox.close()
    reader.join(timeout=10)
    assert not reader.is_alive() and taken == [("red ball", 1.0), None]
    mailbox.put("book", 2.0)
    assert mailbox.take() is None  # closed for good, even with a query left
