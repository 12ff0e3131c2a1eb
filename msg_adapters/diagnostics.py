"""The node's health as diagnostic_msgs/DiagnosticArray (what /diagnostics aggregators read)."""

from __future__ import annotations

from typing import Mapping, Optional

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

#: level names -> DiagnosticStatus levels
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


def diagnostic_array(name: str, level: str, message: str, values: Mapping[str, object], hardware_id: str = "",
                     stamp: Optional[Time] = None) -> DiagnosticArray:
    """One DiagnosticStatus ``name`` at ``level`` (ok, warn or error) with ``values`` as
    key-values (None as an empty string)."""
    pairs = [KeyValue(key=str(key), value="" if value is None else str(value)) for key, value in values.items()]
    status = DiagnosticStatus(level=LEVELS[level], name=name, message=message, hardware_id=hardware_id, values=pairs)
    return DiagnosticArray(header=Header(stamp=stamp or Time()), status=[status])
