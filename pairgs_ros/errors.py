"""The one exception type of the library.

Every failure caused by bad input (a file, a field, a parameter) raises :class:`PairGSError`
with a one-line message; the CLI prints it as ``error: <message>`` and exits with status 2,
the node reports it on ``~/status``.
"""

from __future__ import annotations

import os
import threading
from typing import Optional, Union

PathLike = Union[str, "os.PathLike[str]"]


class PairGSError(Exception):
    """Bad input, described in one line: ``<file>: <what is wrong>`` when a file is known."""

    def __init__(self, message: str, path: Optional[PathLike] = None):
        self.message = " ".join(str(message).split())  # always one line
        self.path = os.fspath(path) if path is not None else None
        super().__init__(f"{self.path}: {self.message}" if self.path else self.message)

    def with_path(self, path: PathLike) -> "PairGSError":
        """The same error attributed to ``path`` (kept when one is already named)."""
        if self.path is not None:
            return self
        return PairGSError(self.message, path)


class BuildCancelled(Exception):
    """A build stopped on request (its ``cancel`` event was set); nothing was written."""


def check_cancel(cancel: Optional[threading.Event]) -> None:
    """Raise BuildCancelled when ``cancel`` is set; long loops call this once per step."""
    if cancel is not None and cancel.is_set():
        raise BuildCancelled("build cancelled")
