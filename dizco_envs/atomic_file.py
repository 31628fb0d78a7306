"""Atomic file writes: a temp file in the same folder, then a rename.

Readers (and a job interrupted mid-write) never see half a file, which is what makes the
project's long jobs resumable. Files are world-readable (0644): they are shipped data.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Call ``write(tmp_path)`` to fill a temp file, then rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)   # mkstemp makes files private
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def atomic_write_json(path: Path, obj: Any, default: Callable[[Any], Any] | None = None) -> None:
    """``obj`` as indented JSON at ``path``; serialised first, so a bad object leaves no file."""
    text = json.dumps(obj, indent=1, default=default)
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))
