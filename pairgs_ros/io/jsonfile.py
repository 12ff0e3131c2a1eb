"""Reading JSON input files with one-line errors.

Every failure of ``json`` on untrusted input, including the ``RecursionError`` its parser raises
for deeply nested arrays or objects, becomes a PairGSError naming the file.
"""

from __future__ import annotations

import json
import os
from typing import Any, Union

from ..errors import PairGSError, PathLike
from .formats.common import read_bytes


def parse_json(text: Union[str, bytes], path: PathLike, what: str = "") -> Any:
    """The value ``text`` (read from ``path``) holds; ``what`` names it in errors (``meta.json``)."""
    prefix = f"{what} is " if what else ""
    try:
        return json.loads(text)
    except RecursionError:
        raise PairGSError(f"{prefix}JSON nested too deeply to read", path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PairGSError(f"{prefix}not valid JSON ({exc})", path) from None


def read_json(path: PathLike) -> Any:
    """The value of the JSON file at ``path`` (UTF-8)."""
    path = os.fspath(path)
    data = read_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PairGSError(f"not valid JSON (not UTF-8: {exc.reason} at byte {exc.start})", path) from None
    return parse_json(text, path)
