"""The converted 2019 human games replay through the engine exactly as they were recorded.

The per-step match rate was measured at 100% (17,971 of 17,971 steps, train and test) once the
legacy format is normalized (see ``dizco_envs/human_data.py``); it is asserted as a floor so a
change to the engine or the conversion that breaks a human transition fails here.
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from dizco_envs.human_data import (
    CONVERSION_KINDS, MISMATCH_KINDS, Game, load_games, read_games, replay, save_games,
)
from dizco_envs.overcooked.layouts import load_layout

MEASURED_MATCH_RATE = 1.0   # measured: 17,971 / 17,971 steps; the floor for every split
EXPECTED = {"train": (8, 9627), "test": (7, 8344)}   # games, steps


@pytest.fixture(scope="module")
def games() -> dict[str, list[Game]]:
    return {split: load_games("counter_circuit", split) for split in EXPECTED}


@pytest.mark.parametrize("split", sorted(EXPECTED))
def test_games_and_steps(games, split):
    gs = games[split]
    assert (len(gs), sum(g.num_steps for g in gs)) == EXPECTED[split]
    assert len({g.game_id for g in gs}) == len(gs)
    for g in gs:
        assert g.layout == "counter_circuit" and g.split == split
        assert g.joint_actions.shape == (g.num_steps, 2) and len(g.states) == g.num_steps + 1
        assert g.joint_actions.min() >= 0 and g.joint_actions.max() <= 5
        assert [s["timestep"] for s in g.states[:3]] == [0, 1, 2]
        assert np.all(np.diff(g.scores) >= 0) and g.soups_delivered.sum() * 5 == g.scores[-1]


def test_train_and_test_pairs_are_disjoint(games):
    train = {w for g in games["train"] for w in g.worker_ids}
    test = {w for g in games["test"] for w in g.worker_ids}
    assert train and test and not train & test


@pytest.mark.parametrize("split", sorted(EXPECTED))
def test_replay_matches_recorded_states(games, split):
    reports = [replay(g) for g in games[split]]
    steps = sum(r.num_steps for r in reports)
    matched = sum(r.num_matched for r in reports)
    assert matched / steps >= MEASURED_MATCH_RATE, [m.step for r in reports for m in r.mismatches][:20]
    for r in reports:
        for m in r.mismatches:
            assert m.kinds and set(m.kinds) <= set(MISMATCH_KINDS), m


def test_start_state_is_the_recorded_one(games):
    layout = load_layout("counter_circuit")
    for g in games["train"] + games["test"]:
        start = tuple(tuple(p["position"]) for p in g.start_state["players"])
        assert start == ((6, 3), (1, 3)) != layout.start_positions
        assert g.start_state["objects"] == [] and g.start_state["timestep"] == 0
        assert set(g.conversion_notes) == set(CONVERSION_KINDS)


def test_conversion_notes_match_the_documented_counts(games):
    total = {k: sum(g.conversion_notes[k] for s in games.values() for g in s) for k in CONVERSION_KINDS}
    assert total == {"cook_tick_overrun": 8165, "idle_soup_tick": 14169, "delivery_points": 183,
                     "start_cells": 15, "frame_discontinuity": 0}


def _tampered(game: Game, t: int, edit) -> Game:
    states = list(game.states)
    states[t] = copy.deepcopy(states[t])
    edit(states[t])
    return dataclasses.replace(game, states=tuple(states))


def test_replay_names_each_kind_of_difference(games):
    """The checker is not vacuous: a recorded state changed by hand is caught and named."""
    g = games["train"][0]
    t_soup = next(t for t, s in enumerate(g.states) if any(o["name"] == "soup" and o["cooking_tick"] > 0
                                                           for o in s["objects"]))

    def move(s):   # onto another free floor cell, carrying what it holds
        taken = {tuple(p["position"]) for p in s["players"]}
        xy = next(c for c in [(1, 1), (6, 1), (1, 3), (6, 3)] if c not in taken)
        s["players"][0]["position"] = xy
        if s["players"][0]["held_object"] is not None:
            s["players"][0]["held_object"]["position"] = xy

    def turn(s):
        s["players"][1]["orientation"] = (0, 1) if tuple(s["players"][1]["orientation"]) != (0, 1) else (0, -1)

    def tick(s):
        soup = next(o for o in s["objects"] if o["name"] == "soup" and o["cooking_tick"] > 0)
        soup["cooking_tick"] = soup["_cooking_tick"] = soup["cooking_tick"] - 1

    cases = [(500, move, "position"), (500, turn, "orientation"), (t_soup, tick, "cook_tick")]
    for t, edit, kind in cases:
        report = replay(_tampered(g, t, edit))
        assert report.mismatches and report.mismatches[0].step == t - 1
        assert kind in report.mismatches[0].kinds
        assert report.num_matched == g.num_steps - len(report.mismatches)
    scores = g.scores.copy()
    scores[10:] += 5
    report = replay(dataclasses.replace(g, scores=scores))
    assert [m.kinds for m in report.mismatches] == [("soups_delivered",)]


def test_save_and_read_round_trip(games, tmp_path):
    path = tmp_path / "games.json.gz"
    save_games(games["test"][:2], path)
    back = read_games(path)
    assert [g.game_id for g in back] == [g.game_id for g in games["test"][:2]]
    for a, b in zip(back, games["test"]):
        assert a.states == b.states and np.array_equal(a.joint_actions, b.joint_actions)
        assert np.array_equal(a.scores, b.scores) and a.worker_ids == b.worker_ids
    assert [p.name for p in tmp_path.iterdir()] == ["games.json.gz"]   # no temp file left behind
    with pytest.raises(ValueError, match="one layout and split"):
        save_games(games["test"][:1] + games["train"][:1], tmp_path / "mixed.json.gz")


def test_bad_layout_or_split_is_refused():
    with pytest.raises(ValueError, match="no human data for layout 'cramped_room'.*counter_circuit"):
        load_games("cramped_room", "train")
    with pytest.raises(ValueError, match="unknown split 'valid'.*train, test"):
        load_games("counter_circuit", "valid")


def test_engine_agrees_with_the_reference_package(games):
    """Every recorded transition, stepped by overcooked 0.2.1 (old dynamics) and by the engine."""
    pytest.importorskip("overcooked")
    from dizco_envs.human_data_cli import reference_disagreements

    bad = {g.game_id: reference_disagreements(g)[:5] for g in games["train"] + games["test"]}
    assert not any(bad.values()), bad
