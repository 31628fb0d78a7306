"""Rendering: the RGB frame shows what the state holds, and the text grid lines up and names everything."""
from __future__ import annotations

import re

import numpy as np
import pytest

from dizco_envs.overcooked import render
from dizco_envs.overcooked.constants import Obj, Terrain
from dizco_envs.overcooked.engine import step
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.render import PLAYER_COLORS, READY_GREEN, render_ansi, render_rgb
from dizco_envs.overcooked.state import EngineState
from dizco_envs.overcooked.state_dict import from_state_dict

TILE = 32


def _soup(xy, ings, tick):
    return {"name": "soup", "position": xy, "_ingredients": [{"name": i, "position": xy} for i in ings],
            "cooking_tick": tick}


def _state(layout, held=(None, None), objects=(), players=((2, 3), (4, 1)), facing=((1, 0), (0, -1))):
    return from_state_dict(layout, {
        "players": [{"position": p, "orientation": f, "held_object": h and {**h, "position": p}}
                    for p, f, h in zip(players, facing, held)],
        "objects": list(objects), "timestep": 7})


def _tile(img: np.ndarray, xy: tuple[int, int], tile: int = TILE) -> np.ndarray:
    x, y = xy
    return img[y * tile:(y + 1) * tile, x * tile:(x + 1) * tile]


def _has_color(region: np.ndarray, color) -> int:
    return int(np.all(region == np.array(color, np.uint8), axis=-1).sum())


@pytest.fixture(scope="module")
def cc():
    return load_layout("counter_circuit")


@pytest.mark.parametrize("name", ["counter_circuit", "multi_strategy"])
@pytest.mark.parametrize("tile", [16, 32, 48])
def test_shape_and_dtype(name, tile):
    layout = load_layout(name)
    img = render_rgb(layout, EngineState.initial(layout), tile=tile)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[1] == layout.width * tile
    assert img.shape[0] > layout.height * tile   # the status bar sits under the grid
    assert img.flags.writeable   # callers may draw on their copy; the cached background stays intact


def test_chefs_in_their_colors_at_their_cells(cc):
    s = _state(cc)
    img = render_rgb(cc, s)
    for p, xy in enumerate(((2, 3), (4, 1))):
        region = _tile(img, xy)
        assert _has_color(region, PLAYER_COLORS[p]) > 20, f"player {p} colour missing at {xy}"
        assert _has_color(region, PLAYER_COLORS[1 - p]) == 0
    assert _has_color(img, PLAYER_COLORS[0]) == _has_color(_tile(img, (2, 3)), PLAYER_COLORS[0])


def test_held_onion_changes_only_the_chef(cc):
    empty = render_rgb(cc, _state(cc))
    holding = render_rgb(cc, _state(cc, held=({"name": "onion"}, None)))
    changed = np.argwhere(np.any(empty != holding, axis=-1))
    assert len(changed) > 10
    ys, xs = changed[:, 0] // TILE, changed[:, 1] // TILE
    assert set(zip(xs.tolist(), ys.tolist())) == {(2, 3)}
    # each held object looks different
    crops = [_tile(render_rgb(cc, _state(cc, held=(h, None))), (2, 3)) for h in
             ({"name": "onion"}, {"name": "dish"}, _soup((2, 3), ["onion"] * 3, 20))]
    assert not np.array_equal(crops[0], crops[1]) and not np.array_equal(crops[1], crops[2])


def test_pot_contents_change_the_pot_tile(cc):
    pot = (3, 0)
    variants = [[], [_soup(pot, ["onion"], -1)], [_soup(pot, ["onion"] * 2, -1)],
                [_soup(pot, ["onion"] * 3, 5)], [_soup(pot, ["onion"] * 3, 12)], [_soup(pot, ["onion"] * 3, 20)]]
    crops = [_tile(render_rgb(cc, _state(cc, objects=v)), pot) for v in variants]
    for i in range(len(crops)):
        for j in range(i + 1, len(crops)):
            assert not np.array_equal(crops[i], crops[j]), f"pot variants {i} and {j} look the same"
    assert _has_color(crops[-1], READY_GREEN) > 10          # the ready mark
    assert _has_color(crops[3], READY_GREEN) == 0           # cooking: no ready mark yet
    other = _tile(render_rgb(cc, _state(cc, objects=variants[-1])), (4, 0))
    assert np.array_equal(other, _tile(render_rgb(cc, _state(cc)), (4, 0)))   # the other pot is untouched


def test_counter_items_are_drawn_and_distinct(cc):
    xy = (3, 2)
    crops = [_tile(render_rgb(cc, _state(cc, objects=o)), xy) for o in
             ([], [{"name": "onion", "position": xy}], [{"name": "tomato", "position": xy}],
              [{"name": "dish", "position": xy}], [_soup(xy, ["onion"] * 3, 20)])]
    assert len({c.tobytes() for c in crops}) == len(crops)


def test_status_bar_shows_score_and_time(cc):
    s = _state(cc)
    h = cc.height * TILE
    base = render_rgb(cc, s)
    scored = render_rgb(cc, s, score=20, time_left=100)
    assert np.array_equal(base[:h], scored[:h])
    assert not np.array_equal(base[h:], scored[h:])
    assert not np.array_equal(scored[h:], render_rgb(cc, s, score=40, time_left=100)[h:])
    assert not np.array_equal(scored[h:], render_rgb(cc, s, score=20, time_left=99)[h:])


def test_deterministic_and_batch_index(cc):
    s = EngineState.initial(cc, num_envs=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        step(cc, s, rng.integers(0, 6, size=(3, 2)))
    first = render_rgb(cc, s, index=1, score=3, time_left=9)
    for fn in (render._background, render._item_sprite, render._pot_sprite, render._chef_sprite,
               render._terrain_sprite, render._text_sprite):
        fn.cache_clear()
    assert np.array_equal(first, render_rgb(cc, s, index=1, score=3, time_left=9))
    assert np.array_equal(first, render_rgb(cc, s.select(1), score=3, time_left=9))
    assert render_ansi(cc, s, index=2) == render_ansi(cc, s.select(2))


def test_tiny_tile_is_refused(cc):
    with pytest.raises(ValueError):
        render_rgb(cc, EngineState.initial(cc), tile=4)


def _cells(text: str) -> list[list[tuple[int, str]]]:
    """(column, token) of every non-blank cell, per grid row."""
    return [[(m.start(), m.group()) for m in re.finditer(r"\S+", line)] for line in text.splitlines()[1:]]


@pytest.mark.parametrize("name", ["counter_circuit", "multi_strategy"])
def test_ansi_shows_players_and_terrain(name):
    layout = load_layout(name)
    s = _state(layout, held=({"name": "onion"}, {"name": "dish"}), players=((1, 3), (3, 1)),
               objects=[_soup((layout.positions_of(Terrain.POT)[0]), ["onion"] * 3, 4)])
    text = render_ansi(layout, s)
    lines = text.splitlines()
    assert "timestep 7" in lines[0] and len(lines) == layout.height + 1
    assert "→0o" in text and "↑1d" in text
    assert "P{øøø16}" in text
    rows = _cells(text)
    width = rows[0][1][0] - rows[0][0][0]            # the top row is all counters, so cells are evenly spaced
    for y, row in enumerate(rows):
        for col, token in row:
            assert col % width == 0, f"row {y} is misaligned at column {col}"
            x = col // width
            ch = layout.grid[y][x]
            if token[0] in "↑↓→←":
                assert layout.terrain[layout.cell(x, y)] == Terrain.FLOOR
            else:
                assert token[0] == ch, f"cell ({x}, {y}) shows {token!r}, grid has {ch!r}"
    grid_chars = {c for row in layout.grid for c in row if c in "XPOTDS"}
    shown = {token[0] for row in rows for _, token in row}
    assert grid_chars <= shown


def test_ansi_shows_counter_items_and_ready_soup(cc):
    s = _state(cc, objects=[{"name": "tomato", "position": (3, 2)}, _soup((4, 0), ["onion"] * 3, 20),
                            _soup((0, 1), ["onion"] * 3, 20)])
    text = render_ansi(cc, s)
    assert "Xt" in text and "P{øøø✓}" in text and "X{øøø✓}" in text
    assert int(s.obj[0, cc.cell(3, 2)]) == Obj.TOMATO
