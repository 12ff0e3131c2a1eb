"""The node's ``~/status`` messages: one JSON object per std_msgs/String."""

from __future__ import annotations

import json
import math
from typing import Any, Dict

from std_msgs.msg import String


def _plain(value: Any) -> Any:
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if hasattr(value, "item") and not isinstance(value, (list, tuple, dict)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def status_message(status: Dict[str, Any]) -> String:
    return String(data=json.dumps(_plain(status), sort_keys=True))


def parse_status(message: String) -> Dict[str, Any]:
    return json.loads(message.data)
