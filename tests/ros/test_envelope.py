"""Opening a query message: its id and stamp off, the rest for the answer path."""

import json

import pytest

from pairgs_ros.query import parse_request
from pairgs_ros.ros.envelope import MAX_ID_CHARS, Envelope, open_envelope


@pytest.mark.parametrize("raw", ["red mug", '{"text": "mug", "mode": "best"}', "{not json", "[1, 2]", "  {}"])
def test_without_id_or_stamp_the_message_is_left_whole(raw):
    assert open_envelope(raw) == Envelope(raw, raw)


def test_id_and_stamp_are_taken_off():
    raw = json.dumps({"text": "mug", "id": "req-42", "mode": "best", "stamp": {"sec": 12, "nanosec": 500}})
    envelope = open_envelope(raw)
    assert (envelope.raw, envelope.id, envelope.stamp, envelope.error) == (raw, "req-42", (12, 500), None)
    request = parse_request(envelope.query)  # the answer path refuses id and stamp: they are gone
    assert (request.text, request.mode) == ("mug", "best")
    assert open_envelope('{"text": "mug", "id": 7}').id == 7


@pytest.mark.parametrize("fields, message, kept_id", [
    ({"id": True}, "query id must be a string", None),
    ({"id": "x" * (MAX_ID_CHARS + 1)}, "query id must be a string", None),
    ({"id": [1]}, "query id must be a string", None),
    ({"id": "a", "stamp": {"sec": 1}}, "query stamp must be", "a"),
    ({"id": "a", "stamp": {"sec": 1, "nanosec": 10 ** 9}}, "query stamp must be", "a"),
    ({"stamp": {"sec": 1.5, "nanosec": 0}}, "query stamp must be", None),
    ({"stamp": {"sec": 2 ** 31, "nanosec": 0}}, "query stamp must be", None),
    ({"stamp": {"sec": 1, "nanosec": 0, "frame": "x"}}, "query stamp must be", None),
    ({"stamp": 5}, "query stamp must be", None),
])
def test_a_bad_id_or_stamp_is_an_error_that_keeps_a_good_id(fields, message, kept_id):
    envelope = open_envelope(json.dumps({"text": "mug", **fields}))
    assert message in envelope.error and envelope.id == kept_id and envelope.stamp is None
    assert "\n" not in envelope.error


def test_texts_become_one_query_each_with_the_other_fields():
    envelope = open_envelope(json.dumps({"texts": ["mug", "tray"], "mode": "best", "id": "both"}))
    assert envelope.error is None and envelope.id == "both"
    requests = [parse_request(query) for query in envelope.texts]
    assert [(r.text, r.mode) for r in requests] == [("mug", "best"), ("tray", "best")]
    assert open_envelope('{"text": "mug", "id": 1}').texts == ()


@pytest.mark.parametrize("fields, message", [
    ({"texts": [], "id": "a"}, "query texts must be a list of 1 to 16 strings, got []"),
    ({"texts": "mug", "id": "a"}, "query texts must be a list"),
    ({"texts": ["mug", 3], "id": "a"}, "query texts must be a list"),
    ({"texts": ["x"] * 17, "id": "a"}, "query texts must be a list of 1 to 16"),
    ({"texts": ["mug"], "text": "tray", "id": "a"}, 'a query has "text" or "texts", not both'),
])
def test_bad_texts_are_an_error_that_keeps_the_id(fields, message):
    envelope = open_envelope(json.dumps(fields))
    assert message in envelope.error and envelope.id == "a" and envelope.texts == ()
