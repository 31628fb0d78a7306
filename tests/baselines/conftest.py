"""Fixtures shared by the baselines' tests."""
from __future__ import annotations

import pytest


@pytest.fixture
def ppo_dirs(tmp_path, monkeypatch):
    """PPO exports to a scratch checkpoints folder and keeps its runs/ under tmp_path."""
    from baselines import ppo
    monkeypatch.setattr(ppo, "CHECKPOINTS", tmp_path / "checkpoints")
    monkeypatch.chdir(tmp_path)   # runs/ is relative to the working directory
    return tmp_path
