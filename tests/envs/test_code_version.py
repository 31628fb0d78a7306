"""code_version: the commit a result reproduces at, read from git, never guessed."""
import shutil
import subprocess

import pytest

from dizco_envs.code_version import code_version

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(root, *args) -> str:
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, text=True).stdout


@pytest.fixture
def repo(tmp_path):
    """A checkout with one commit of one tracked file, ``a.py``."""
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    _git(tmp_path, "add", "a.py")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    return tmp_path


@needs_git
def test_a_clean_checkout_reports_its_head_and_not_dirty(repo):
    head = _git(repo, "rev-parse", "HEAD").strip()
    assert code_version(repo) == {"commit": head, "dirty": False}
    # An untracked output (what a run writes) is not a change to the code ...
    (repo / "result.json").write_text("{}")
    assert code_version(repo)["dirty"] is False
    # ... an edit to a tracked file is.
    (repo / "a.py").write_text("x = 2\n")
    assert code_version(repo) == {"commit": head, "dirty": True}


def test_outside_a_checkout_nothing_is_guessed(tmp_path):
    assert code_version(tmp_path) == {"commit": None, "dirty": None}


@needs_git
def test_a_folder_inside_another_repository_is_not_taken_for_a_checkout(repo):
    # An installed copy of the package can live in a virtual environment kept inside some other
    # project's clone: that clone's commit says nothing about this code.
    inner = repo / "venv" / "site-packages"
    inner.mkdir(parents=True)
    assert code_version(inner) == {"commit": None, "dirty": None}
    assert code_version(repo)["commit"] is not None
