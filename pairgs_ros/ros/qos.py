"""The QoS profiles of the node's topics."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def latched_qos(depth: int = 1) -> QoSProfile:
    """RELIABLE + TRANSIENT_LOCAL, KEEP_LAST ``depth``: a late subscriber gets the last message(s),
    and volatile or best-effort subscribers stay compatible."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: The depth of ``~/query`` on both sides: a burst of requests waits in the queue (a request
#: that overflows it is lost unseen, by DDS, on the publisher's side or the node's).
QUERY_DEPTH = 256


def query_qos() -> QoSProfile:
    """RELIABLE + VOLATILE, KEEP_LAST QUERY_DEPTH: what the node subscribes ``~/query`` with and
    what a client that sends bursts should publish with."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUERY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
