"""Writing a file so that a reader never sees half of it: the one helper every writer uses.

``atomic_write(path, write)`` calls ``write(tmp)`` on a temporary file beside ``path`` (same
folder, same suffix, so writers that go by the suffix — SB3's ``save``, mediapy — still work),
flushes it to disk and renames it over ``path``; on failure the temporary file is removed and
``path`` is untouched.  Temporaries are named ``.NAME.PID.tmp.SUFFIX`` (what
``learning.checkpoints.remove_stale_temporaries`` clears).  This module imports nothing of the
package.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write", "atomic_write_text", "temporary_name", "fsync_file"]


def temporary_name(path: Path) -> Path:
    """The temporary file ``atomic_write`` writes ``path`` through."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


def fsync_file(path: Path) -> None:
    """Flush ``path``'s data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path, write: Callable[[Path], object]) -> Path:
    """``write(tmp)``, then ``tmp`` renamed over ``path``; returns ``path``."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        write(tmp)
        fsync_file(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_write_text(path, text: str) -> Path:
    """``text`` into ``path`` through ``atomic_write``."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))
