"""Atomic file writes: a reader never sees a half-written file."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from typing import Iterator

from ..errors import PairGSError, PathLike


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[str]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    The temporary name keeps ``path``'s extension, so writers that dispatch on it (numpy's
    ``.npz``, PIL's ``.png``) behave as for the real name. On error the temporary is removed.
    The file gets the mode a plain ``open(path, "w")`` would give it: the old file's mode when
    it replaces one, else 0666 less the umask (the temporary itself is created 0600).
    PairGSError, before the caller writes anything, when ``path`` is a folder or its folder
    cannot be made or written to.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise PairGSError("is a folder: give a file name", path)
    directory = os.path.dirname(path) or "."
    suffix = os.path.splitext(path)[1]
    try:
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=f".tmp{suffix}", dir=directory)
    except OSError as exc:
        raise PairGSError(f"cannot be written ({exc.strerror or exc} in {exc.filename or directory})", path) from None
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, _mode_for(path))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _mode_for(path: str) -> int:
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _umask() -> int:
    # The umask can only be read by setting it; /proc reads it without that race.
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text)
