"""code_version: the commit a result reproduces at, read from git, never guessed."""
import shutil
import subprocess

import pytest

from dizco_envs.code_version import code_version

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(root, *args):
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


@needs_git
def test_a_clean_checkout_reports_its_head_and_not_dirty(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    _git(tmp_path, "add", "a.py")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert code_version(tmp_path) == {"commit": head, "dirty": False}
    # An untracked output (what a run writes) is not a change to the code ...
    (tmp_path / "result.json").write_text("{}")
    assert code_version(tmp_path)["dirty"] is False
    # ... an edit to a tracked file is.
    (tmp_path / "a.py").write_text("x = 2\n")
    assert code_version(tmp_path) == {"commit": head, "dirty": True}


def test_outside_a_checkout_nothing_is_guessed(tmp_path):
    assert code_version(tmp_path) == {"commit": None, "dirty": None}


@needs_git
def test_a_folder_inside_another_repository_is_not_taken_for_a_checkout(tmp_path):
    # An installed copy of the package can live in a virtual environment kept inside some other
    # project's clone: that clone's commit says nothing about this code.
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    _git(tmp_path, "add", "a.py")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    inner = tmp_path / "venv" / "site-packages"
    inner.mkdir(parents=True)
    assert code_version(inner) == {"commit": None, "dirty": None}
    assert code_version(tmp_path)["commit"] is not None
