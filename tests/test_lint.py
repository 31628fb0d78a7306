"""The repository stays clean under its own lint rules ([tool.ruff] in pyproject.toml; ruff is a
dev dependency, so a missing ruff fails here with "No module named ruff")."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
