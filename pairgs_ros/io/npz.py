"""Reading ``.npz`` files that may be damaged (an interrupted copy, a flipped bit).

``np.load`` checks a member's CRC-32 only when a read reaches the member's end, and it reads
exactly the bytes the ``.npy`` header announces: a bit flipped in a header's length field makes
it read an array shifted by a few bytes, never reach the end, and so return wrong numbers with
no error. :func:`read_npz` reads each member whole (``zipfile`` then checks its CRC), parses
it with numpy's own ``.npy`` reader, and requires the array to end where the member ends.
"""

from __future__ import annotations

import io
import os
import tokenize
import zipfile
import zlib
from typing import Dict

import numpy as np

from ..errors import PairGSError, PathLike

#: What zipfile and numpy's .npy header parser raise for damaged bytes: a bad directory or CRC
#: (BadZipFile), bad deflate data (zlib.error), a flipped flag read as encryption (RuntimeError)
#: or as an unknown version or method (NotImplementedError), a header dict that no longer parses
#: (SyntaxError, TokenError, ValueError) or announces an absurd shape (MemoryError, OverflowError).
DAMAGE = (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile, zipfile.LargeZipFile,
          zlib.error, RuntimeError, NotImplementedError, SyntaxError, tokenize.TokenError, MemoryError,
          OverflowError)


def read_npz(path: PathLike) -> Dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path`` by name, without unpickling anything.

    Raises PairGSError (one line, naming ``path``) when the file is missing, is a folder, or is
    not a whole, undamaged ``.npz``.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise PairGSError("is a folder, not a .npz file", path)
    arrays = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                arrays[name] = _read_member(info.filename, archive.read(info))  # read whole: CRC checked
    except FileNotFoundError:
        raise PairGSError("no such file", path) from None
    except DAMAGE as exc:
        reason = " ".join(str(exc).split())[:120]
        raise PairGSError(f"not a readable .npz file ({type(exc).__name__}{': ' + reason if reason else ''})",
                          path) from None
    return arrays


def _read_member(name: str, data: bytes) -> np.ndarray:
    """The array a ``.npy`` member holds; ValueError unless it is exactly one numeric array."""
    buffer = io.BytesIO(data)
    version = np.lib.format.read_magic(buffer)
    if version == (1, 0):
        _, _, dtype = np.lib.format.read_array_header_1_0(buffer)
    elif version == (2, 0):
        _, _, dtype = np.lib.format.read_array_header_2_0(buffer)
    else:
        raise ValueError(f"{name}: .npy version {version} is not one numpy writes for numeric arrays")
    if dtype.hasobject:
        raise ValueError(f"{name} holds Python objects, not numbers")
    buffer.seek(0)
    array = np.lib.format.read_array(buffer, allow_pickle=False)
    if buffer.tell() != len(data):
        raise ValueError(f"{name} has {len(data) - buffer.tell()} bytes beyond its array")
    return array
