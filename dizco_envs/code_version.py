"""Which code made a result: the git commit of the checkout, and whether it had uncommitted changes.

Why: a result records the command that made it, but the command's defaults move with the code
(the real-time agent's replan threshold went from 8 to 16 after many real-time results were
written). The command reproduces the result at the commit it was run at; with the commit recorded
beside it, that is a lookup rather than an archaeology of the record.

Outside a git checkout (an installed wheel, a tarball) both fields are None: nothing is guessed,
nor when the folder sits inside some other repository (a virtual environment kept in a checkout
of another project) rather than being that checkout's root.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

# The folder above the package: the checkout's root when the project runs from a clone.
_ROOT = Path(__file__).resolve().parent.parent


def _git(*args: str, root: Path) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None       # no git on this machine, or it hung
    return out.stdout if out.returncode == 0 else None


def code_version(root: Path | None = None) -> dict[str, str | bool | None]:
    """``{"commit": 40-hex sha or None, "dirty": bool or None}`` of the checkout at ``root``.

    ``dirty`` counts tracked files only: a run writes its own outputs (untracked) while it runs,
    which says nothing about the code that ran."""
    root = _ROOT if root is None else Path(root)
    top = _git("rev-parse", "--show-toplevel", root=root)
    if top is None or Path(top.strip()).resolve() != root.resolve():
        return {"commit": None, "dirty": None}
    sha = _git("rev-parse", "--verify", "HEAD", root=root)
    if sha is None:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no", root=root)
    return {"commit": sha.strip(), "dirty": None if status is None else bool(status.strip())}
