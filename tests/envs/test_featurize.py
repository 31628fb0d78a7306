"""Our featurizer against stored overcooked_ai 1.1.0 ``featurize_state`` outputs.

The reference features were computed offline (``make_featurize_reference.py``) because the
reference needs numpy<2; the stored states come from our engine's rollouts on both shipped
layouts, plus a test-only split kitchen that has unreachable targets and tied distances.
"""
from __future__ import annotations

import gzip
import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from dizco_envs.overcooked.featurize import FEATURES, featurize
from dizco_envs.overcooked.layouts import Layout, layout_from_grid, load_layout
from dizco_envs.overcooked.state import EngineState
from dizco_envs.overcooked.state_dict import from_state_dict

DATA = Path(__file__).parent / "data" / "featurize_reference.json.gz"
LAYOUTS = ["counter_circuit", "multi_strategy", "split_kitchen"]
SHIPPED = {"counter_circuit", "multi_strategy"}


@lru_cache(maxsize=None)
def _data() -> dict:
    with gzip.open(DATA, "rt", encoding="utf-8") as f:
        return json.load(f)


@lru_cache(maxsize=None)
def _layout(layout_name: str) -> Layout:
    spec = _data()["layouts"][layout_name]
    if layout_name in SHIPPED:
        layout = load_layout(layout_name)
        assert list(layout.grid) == spec["grid"], "the layout changed since the reference data was made"
        return layout
    return layout_from_grid(layout_name, spec["grid"], spec["orders"])


@lru_cache(maxsize=None)
def _reference(layout_name: str) -> tuple[EngineState, np.ndarray]:
    """All stored states of one layout as a batch, with their (B, 2, 96) reference features."""
    records = [r for r in _data()["records"] if r["layout"] == layout_name]
    layout = _layout(layout_name)
    states = EngineState.stack([from_state_dict(layout, r["state"]) for r in records])
    return states, np.array([r["features"] for r in records], dtype=np.float32)


@pytest.mark.parametrize("layout_name", LAYOUTS)
def test_batch_matches_reference(layout_name):
    states, want = _reference(layout_name)
    assert states.num_envs >= 300
    got = featurize(_layout(layout_name), states)
    bad = np.flatnonzero((got != want).any(axis=(1, 2)))
    if bad.size:
        b = bad[0]
        i, cols = np.nonzero(got[b] != want[b])
        raise AssertionError(f"{bad.size} of {states.num_envs} states differ; first: state {b}, "
                             f"player rows {i.tolist()}, columns {cols.tolist()}, "
                             f"ours {got[b][i, cols].tolist()} vs reference {want[b][i, cols].tolist()}")


@pytest.mark.parametrize("layout_name", LAYOUTS)
def test_single_states_match_batch(layout_name):
    """A batch of one gives the same row as inside a large batch (no cross-row leakage)."""
    states, want = _reference(layout_name)
    layout = _layout(layout_name)
    for b in range(0, states.num_envs, 37):
        np.testing.assert_array_equal(featurize(layout, states.select(b))[0], want[b])


@pytest.mark.parametrize("layout_name", LAYOUTS)
def test_shape_and_dtype(layout_name):
    layout = _layout(layout_name)
    out = featurize(layout, EngineState.initial(layout, 3))
    assert out.shape == (3, 2, FEATURES) == (3, 2, 96)
    assert out.dtype == np.float32
    # Player-centric: each row starts with its own 46 features, then the partner's.
    np.testing.assert_array_equal(out[:, 0, :46], out[:, 1, 46:92])
    np.testing.assert_array_equal(out[:, 0, 92:94], -out[:, 1, 92:94])


def test_input_state_is_not_modified():
    layout = load_layout("multi_strategy")
    states, _ = _reference("multi_strategy")
    before = states.copy()
    featurize(layout, states)
    assert states.equal(before).all()
