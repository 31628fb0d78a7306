"""Atomic writes: the whole new file or the old one, never half of either, and no temp left behind."""
from __future__ import annotations

import json
import stat

import pytest

from dizco_envs.atomic_file import atomic_write, atomic_write_json


def test_json_lands_whole_and_world_readable(tmp_path):
    path = tmp_path / "sub" / "table.json"
    atomic_write_json(path, {"rows": [1, 2], "set": {3}}, default=sorted)
    assert json.loads(path.read_text()) == {"rows": [1, 2], "set": [3]}
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert [p.name for p in path.parent.iterdir()] == ["table.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "table.json"
    atomic_write_json(path, {"old": True})
    with pytest.raises(TypeError):
        atomic_write_json(path, {"new": object()})             # not serialisable: fails before writing

    def half_then_crash(tmp: str) -> None:
        with open(tmp, "w") as f:
            f.write('{"new": ')
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, half_then_crash)
    assert json.loads(path.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["table.json"]
