"""Writing files so that no reader ever sees half of one."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomically(path, write) -> None:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it into
    place (the folder is created; the temporary file never outlives a failure)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    atomically(path, lambda tmp: Path(tmp).write_text(text))
