"""Saving live games in the converted human data's per-step format, so new play joins the old.

A finished game becomes a ``human_data.Game``: the start state and every recorded state (T+1), the
joint actions (T) and the running score in the 2019 server's units (5 points per soup, so
``Game.soups_delivered`` and ``human_data.replay`` read it as they read the 2019 games). It is
written with ``human_data.save_games`` (one game per ``.json.gz``, atomically) and read back with
``human_data.read_games``. A small ``.meta.json`` beside it keeps what the format has no field for:
the partner, the person's seat, the tick rate and the end-of-game summary.

The stored compact state is the 2019 legacy soup form ``[ingredient, count, tick]``, which holds one
kind of ingredient; a mixed soup (possible on layouts with tomatoes) cannot be written and raises
``RecordingError`` rather than saving a game that would not replay.
"""
from __future__ import annotations

import os
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.human_data import HUMAN_POINTS_PER_SOUP, Game, expand_state, read_games, save_games
from dizco_envs.overcooked.constants import DELTA_TO_DIRECTION
from dizco_envs.overcooked.layouts import load_layout

LIVE_SPLIT = "live"          # the Game.split of recorded live games (not the 2019 train/test split)
META_FORMAT, META_VERSION = "dizco-live-meta", 1


class RecordingError(ValueError):
    """A game that the per-step human-data format cannot hold."""


def _legacy_item(o: dict | None, where: str):
    if o is None:
        return None
    if o["name"] != "soup":
        return o["name"]
    names = [i["name"] for i in o["_ingredients"]]
    if len(set(names)) > 1:
        raise RecordingError(f"{where}: a mixed soup {names} has no legacy form [ingredient, count, tick]")
    tick, n = int(o["cooking_tick"]), len(names)
    if tick == 0:   # legacy tick 0 reads back as idle; the engine never holds a full soup at tick 0
        raise RecordingError(f"{where}: a soup at cooking tick 0 cannot be written in the legacy form")
    return [names[0] if names else "onion", n, 0 if tick < 0 else tick]


def compact_state(state: dict[str, Any]) -> list:
    """The stored form ``[p0, p1, objects]`` of a reference state dict (inverse of ``expand_state``)."""
    players = []
    for p, pd in enumerate(state["players"]):
        x, y = (int(v) for v in pd["position"])
        players.append([x, y, int(DELTA_TO_DIRECTION[tuple(pd["orientation"])]),
                        _legacy_item(pd["held_object"], f"player {p} at step {state['timestep']}")])
    objects = sorted(([int(o["position"][0]), int(o["position"][1]),
                       _legacy_item(o, f"object at {list(o['position'])} at step {state['timestep']}")]
                      for o in state["objects"]), key=lambda o: (o[1], o[0]))
    return [*players, objects]


def make_game(layout: str, states: Sequence[dict], joint_actions: Sequence[Sequence[int]],
              soups: Sequence[int], game_id: str, worker_ids: tuple[int, ...] = ()) -> Game:
    """A ``Game`` from a live game's states (T+1), joint actions (T) and soups per step (T)."""
    lay = load_layout(layout)
    actions = np.asarray(joint_actions, np.int8).reshape(-1, 2)
    if len(states) != len(actions) + 1 or len(soups) != len(actions):
        raise RecordingError(f"{len(actions)} joint actions need {len(actions) + 1} states and as many "
                             f"soup counts; got {len(states)} and {len(soups)}")
    if not len(actions):
        raise RecordingError("a game with no steps has nothing to record")
    compact = tuple(compact_state(s) for s in states)
    scores = np.cumsum(np.asarray(soups, np.int64)) * HUMAN_POINTS_PER_SOUP
    actions.setflags(write=False)
    scores.setflags(write=False)
    expanded = tuple(expand_state(lay, c, t) for t, c in enumerate(compact))
    return Game(layout, LIVE_SPLIT, game_id, tuple(worker_ids), actions, expanded, scores, {}, compact)


def new_game_id(layout: str, partner: str, human_seat: str, now: datetime | None = None) -> str:
    stamp = (now or datetime.now(timezone.utc)).strftime("%Y%m%dT%H%M%SZ")
    return f"live/{layout}/{partner}/human-{human_seat}/{stamp}-{uuid.uuid4().hex[:6]}"


def game_path(directory: str | os.PathLike, game_id: str) -> Path:
    """``DIR/<layout>_<partner>_<stamp>.json.gz``: file names sort by time and name the partner."""
    _, layout, partner, _, stamp = game_id.split("/")
    safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in f"{layout}_{partner}_{stamp}")
    return Path(directory) / f"{safe}.json.gz"


def save_game(game: Game, directory: str | os.PathLike, meta: dict[str, Any] | None = None) -> Path:
    """Write one game (``save_games``) and its ``.meta.json``; returns the game file's path."""
    path = game_path(directory, game.game_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_games([game], path)
    doc = {"format": META_FORMAT, "version": META_VERSION, "game_id": game.game_id, "layout": game.layout,
           "num_steps": game.num_steps, "soups": int(game.soups_delivered.sum()), **(meta or {})}
    atomic_write_json(path.with_name(path.name[: -len(".json.gz")] + ".meta.json"), doc)
    return path


def load_recorded(directory: str | os.PathLike) -> list[Game]:
    """Every recorded live game in ``directory``, oldest first."""
    return [g for p in sorted(Path(directory).glob("*.json.gz")) for g in read_games(p)]
