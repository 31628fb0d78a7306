"""The 2019 human-human Overcooked games (Carroll et al. 2019), converted to the reference format.

Source: ``clean_{train,test}_trials.pickle`` in the PyPI sdist of ``overcooked-ai==1.1.0`` (MIT);
``python -m dizco_envs.human_data_cli`` rebuilds ``dizco_envs/data/human/``. Only Counter Circuit
(``random3`` in the data) is converted: 8 train games (9,627 steps), 7 test games (8,344 steps).

What the data is (checked on every Counter Circuit row):

- One row per server tick, keyed by ``workerid_num`` (one id per game: every row has
  ``is_leader`` True, so the data names one worker per pair; the split is by pair),
  ``round_num`` (always 3), ``run`` (``run-1``/``run-2``); ``cur_gameloop`` counts 0..T-1 with
  no gap and the rows are contiguous, in step order. ``state`` of row t+1 equals
  ``next_state`` of row t at all 17,956 links: no frame is dropped or duplicated.
- ``joint_action`` is a string ``[a0, a1]`` with each action a direction ``[dx, dy]``
  (``[0, 0]`` = STAY) or ``'INTERACT'``; ``is_wait`` is exactly "both players STAY".
- ``reward`` is the step's points, ``score`` their running sum including the step.
- Games run on wall time (180 s at ~150 ms per tick), so slower servers logged fewer steps:
  1,204 steps in 12 games, 1,199, 1,192 and 1,132 (median tick 160 ms) in the others.

Kinds of difference between the human-game server and the reference old dynamics
(``overcooked`` 0.2.1, ``old_dynamics=True``), with counts over the 15 games:

- ``cook_tick_overrun`` (normalized in conversion): the server's cooking tick keeps counting
  past the cook time (up to 138); the reference stops at 20 (ready). 8,165 soup observations
  (5,291 in pots, 2,773 held, 101 on counters) are clamped to 20; a soup is ready at 20 in both.
- ``idle_soup_tick`` (normalized): a pot with 1-2 onions is ``['onion', n, 0]`` in the legacy
  format and ``cooking_tick`` -1 (idle) in the reference; 14,169 observations. No 3-onion soup
  ever has tick 0 (the third onion starts cooking in the same step, tick 1, in both).
- ``delivery_points`` (scale only): the server scores 5 points per soup, the reference 20;
  183 deliveries. Replay compares soups delivered, not points.
- ``start_cells``: the games start with player 1 on (6, 3) and player 2 on (1, 3), not on the
  layout file's cells 1 (3, 3) and 2 (3, 1); all 15 games. The recorded first state is the start.
- ``order_list``/``pot_explosion``: the server keeps ``order_list == ['onion']`` (served
  forever) and never explodes a pot (0 of 17,986 states); they map to ``all_orders`` = 3 onions.
- ``timestep``: not recorded; the step index (= ``cur_gameloop``) is used.

Kinds that could have differed but did not (each checked by replay): orientation on blocked
moves (4,774 moves into a non-floor cell turn the player in place, as in the reference),
collisions (177: both players stay, movers still turn), orientation after INTERACT (2,144,
unchanged), frames dropped or duplicated (0). With the normalizations above, every one of the
17,971 recorded transitions equals our engine's step, and the reference package agrees with the
engine on all of them -- next state, sparse and shaped rewards, event flags (checked by
``human_data_cli.reference_disagreements``). So ``MISMATCH_KINDS`` below are the named ways a
replayed step *could* differ, and the measured count of each is 0.
"""
from __future__ import annotations

import gzip
import json
import os
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .overcooked.constants import DELTA_TO_DIRECTION, DIRECTION_DELTAS, Terrain
from .overcooked.engine import step
from .overcooked.layouts import Layout, load_layout
from .overcooked.state_dict import from_state_dict, to_state_dict

DATA_PACKAGE = "dizco_envs.data.human"
SPLITS = ("train", "test")
HUMAN_LAYOUT_NAMES = {"counter_circuit": "random3"}   # our name -> the data's layout_name
HUMAN_POINTS_PER_SOUP = 5                             # the 2019 server's delivery reward
FORMAT = "dizco-human-games"
FORMAT_VERSION = 1
# Named ways a replayed step can differ from the recorded one (see ``replay``).
MISMATCH_KINDS = ("position", "orientation", "held_object", "pot_contents", "cook_tick",
                  "counter_objects", "soups_delivered")
# Legacy-format normalizations counted per game by ``convert`` (see the module docstring).
CONVERSION_KINDS = ("cook_tick_overrun", "idle_soup_tick", "delivery_points", "start_cells",
                    "frame_discontinuity")

_ACTION_OF_DELTA = {tuple(int(v) for v in d): i for i, d in enumerate(DIRECTION_DELTAS)}
_ACTION_OF_DELTA[(0, 0)] = 4
_INTERACT = 5


@dataclass(frozen=True, eq=False)
class Game:
    """One recorded human-human game, in the reference (``OvercookedState.to_dict``) format.

    ``states`` has T+1 entries: ``states[t]`` is the kitchen before ``joint_actions[t]``;
    ``scores[t]`` is the server's running score (5 points per soup) after step t.
    """

    layout: str
    split: str
    game_id: str
    worker_ids: tuple[int, ...]
    joint_actions: np.ndarray = field(repr=False)            # (T, 2) int8, reference action indices
    states: tuple[dict[str, Any], ...] = field(repr=False)   # (T+1) reference dicts, timestep = step
    scores: np.ndarray = field(repr=False)                   # (T,) int64
    conversion_notes: dict[str, int] = field(default_factory=dict)
    compact_states: tuple = field(default=(), repr=False)   # the stored form of ``states`` (lossless)

    @property
    def start_state(self) -> dict[str, Any]:
        return self.states[0]

    @property
    def num_steps(self) -> int:
        return int(self.joint_actions.shape[0])

    @property
    def soups_delivered(self) -> np.ndarray:
        """(T,) soups delivered at each step, from the recorded score."""
        return np.diff(self.scores, prepend=0) // HUMAN_POINTS_PER_SOUP


# ----------------------------------------------------------------------------- compact states
# A compact state is [player0, player1, objects]; a player is [x, y, direction, item] and an
# object [x, y, item]; an item is null, a name, or a legacy soup [ingredient, count, tick].
# Ticks are kept as recorded (lossless); expansion normalizes them to the reference.

def _legacy_item(o: dict | None):
    if o is None:
        return None
    return [str(o["state"][0]), int(o["state"][1]), int(o["state"][2])] if o["name"] == "soup" else o["name"]


def _compact_legacy_state(s: dict) -> list:
    players = [[*map(int, p["position"]), int(DELTA_TO_DIRECTION[tuple(p["orientation"])]),
                _legacy_item(p.get("held_object"))] for p in s["players"]]
    objects = sorted(([*map(int, o["position"]), _legacy_item(o)] for o in s["objects"].values()),
                     key=lambda o: (o[1], o[0]))
    return [*players, objects]


def _expand_item(layout: Layout, item, xy: tuple[int, int]) -> dict | None:
    if item is None:
        return None
    if isinstance(item, str):
        return {"name": item, "position": xy}
    ingredient, n, t = item
    # Legacy tick 0 = not cooking; past the cook time the reference soup simply stays ready.
    tick = -1 if (n < 3 or t == 0) else min(int(t), layout.cook_time)
    idle, ready = tick < 0, tick >= layout.cook_time
    return {"name": "soup", "position": xy, "_ingredients": [{"name": ingredient, "position": xy} for _ in range(n)],
            "cooking_tick": tick, "is_cooking": not idle and not ready, "is_ready": ready,
            "is_idle": idle, "cook_time": -1 if idle else layout.cook_time, "_cooking_tick": tick}


def expand_state(layout: Layout, compact: list, timestep: int) -> dict[str, Any]:
    """The reference state dict of a compact state (orders: the layout's; no bonus orders)."""
    players = []
    for x, y, d, item in compact[:2]:
        players.append({"position": (x, y), "orientation": tuple(int(v) for v in DIRECTION_DELTAS[d]),
                        "held_object": _expand_item(layout, item, (x, y))})
    objects = [_expand_item(layout, item, (x, y)) for x, y, item in compact[2]]
    orders = [{"ingredients": tuple(sorted(["onion"] * no + ["tomato"] * nt))} for no, nt in layout.orders]
    return {"players": players, "objects": objects, "bonus_orders": [], "all_orders": orders,
            "timestep": int(timestep)}


def _note_soups(compact: list, cook_time: int, notes: Counter) -> None:
    items = [p[3] for p in compact[:2]] + [o[2] for o in compact[2]]
    for item in items:
        if isinstance(item, list):
            notes["idle_soup_tick"] += item[1] < 3
            notes["cook_tick_overrun"] += item[1] == 3 and item[2] > cook_time


# ----------------------------------------------------------------------------- conversion
def _action(a) -> int:
    return _INTERACT if a == "INTERACT" else _ACTION_OF_DELTA[tuple(a)]


def _terrain_of(grid: Iterable[str]) -> tuple[str, ...]:
    return tuple("".join(" " if c.isdigit() else c for c in row) for row in grid)


def convert(pickle_path: str | os.PathLike, split: str, layout: str = "counter_circuit") -> list[Game]:
    """Every game of ``layout`` in one trials pickle, converted (needs pandas; trusted file only)."""
    import ast
    import pandas as pd

    _check_split(split)
    lay = _check_layout(layout)
    df = pd.read_pickle(pickle_path)
    df = df[df["layout_name"] == HUMAN_LAYOUT_NAMES[layout]]
    games = []
    for (worker, round_num, run), g in df.groupby(["workerid_num", "round_num", "run"], sort=True):
        g = g.sort_values("cur_gameloop")
        if _terrain_of(ast.literal_eval(g["layout"].iloc[0])) != _terrain_of(lay.grid):
            raise ValueError(f"game worker {worker}: its grid differs from layout {layout!r}")
        loops = g["cur_gameloop"].to_numpy()
        if not np.array_equal(loops, np.arange(len(g))):
            raise ValueError(f"game worker {worker}: cur_gameloop is not 0..{len(g) - 1}")
        raw = [ast.literal_eval(s) for s in g["state"]]
        last = ast.literal_eval(g["next_state"].iloc[-1])
        nexts = g["next_state"].tolist()
        notes = Counter({k: 0 for k in CONVERSION_KINDS})
        notes["frame_discontinuity"] = sum(raw[t + 1] != ast.literal_eval(nexts[t]) for t in range(len(raw) - 1))
        if any(s["pot_explosion"] for s in raw + [last]):
            raise ValueError(f"game worker {worker}: a pot exploded; the reference has no explosions")
        compact = [_compact_legacy_state(s) for s in raw + [last]]
        for c in compact:
            _note_soups(c, lay.cook_time, notes)
        rewards = g["reward"].to_numpy()
        notes["delivery_points"] = int(rewards.sum()) // HUMAN_POINTS_PER_SOUP
        starts = tuple(tuple(p[:2]) for p in compact[0][:2])
        notes["start_cells"] = int(starts != lay.start_positions)
        actions = np.array([[_action(a) for a in ast.literal_eval(j)] for j in g["joint_action"]], np.int8)
        name = f"{HUMAN_LAYOUT_NAMES[layout]}/{run}/worker{worker}/round{int(round_num)}"
        games.append(_make_game(layout, split, name, (int(worker),), actions, compact, g["score"].to_numpy(),
                                dict(notes)))
    return games


def _make_game(layout: str, split: str, game_id: str, workers: tuple[int, ...], actions: np.ndarray,
               compact: list, scores, notes: dict[str, int]) -> Game:
    lay = load_layout(layout)
    actions = np.asarray(actions, np.int8).reshape(-1, 2)
    scores = np.asarray(scores).astype(np.int64)
    if len(compact) != len(actions) + 1 or len(scores) != len(actions):
        raise ValueError(f"game {game_id}: {len(actions)} actions need {len(actions) + 1} states and "
                         f"{len(actions)} scores, got {len(compact)} and {len(scores)}")
    actions.setflags(write=False)
    scores.setflags(write=False)
    states = tuple(expand_state(lay, c, t) for t, c in enumerate(compact))
    return Game(layout, split, game_id, workers, actions, states, scores, notes, tuple(compact))


# ----------------------------------------------------------------------------- files
def save_games(games: list[Game], path: str | os.PathLike) -> None:
    """Write ``games`` to ``path`` (.json.gz) atomically: a temp file in the folder, then rename."""
    path = Path(path)
    if not games:
        raise ValueError("no games to save")
    layouts, splits = {g.layout for g in games}, {g.split for g in games}
    if len(layouts) != 1 or len(splits) != 1:
        raise ValueError(f"one file holds one layout and split, got {sorted(layouts)} / {sorted(splits)}")
    doc = {"format": FORMAT, "version": FORMAT_VERSION, "layout": games[0].layout, "split": games[0].split,
           "state_encoding": "[p0, p1, objects]; player [x, y, dir, item]; object [x, y, item]; item null | "
                             "name | [ingredient, count, legacy_tick]",
           "games": [{"game_id": g.game_id, "worker_ids": list(g.worker_ids),
                      "actions": ["".join(map(str, g.joint_actions[:, p])) for p in range(2)],
                      "scores": g.scores.tolist(), "conversion_notes": g.conversion_notes,
                      "states": list(g.compact_states)} for g in games]}
    data = gzip.compress(json.dumps(doc, separators=(",", ":")).encode(), compresslevel=9, mtime=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)   # mkstemp makes it private; the data file is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _parse(doc: dict, where: str) -> list[Game]:
    if doc.get("format") != FORMAT or doc.get("version") != FORMAT_VERSION:
        raise ValueError(f"{where}: not a {FORMAT} v{FORMAT_VERSION} file")
    out = []
    for g in doc["games"]:
        acts = np.array([[int(c) for c in row] for row in g["actions"]], np.int8).T
        out.append(_make_game(doc["layout"], doc["split"], g["game_id"], tuple(g["worker_ids"]), acts,
                              g["states"], g["scores"], g["conversion_notes"]))
    return out


def read_games(path: str | os.PathLike) -> list[Game]:
    """Games from a file written by ``save_games``."""
    return _parse(json.loads(gzip.decompress(Path(path).read_bytes())), str(path))


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid splits: {', '.join(SPLITS)}")


def _check_layout(layout: str) -> Layout:
    if layout not in HUMAN_LAYOUT_NAMES:
        raise ValueError(f"no human data for layout {layout!r}; layouts with human data: "
                         f"{', '.join(sorted(HUMAN_LAYOUT_NAMES))}")
    return load_layout(layout)


def load_games(layout: str = "counter_circuit", split: str = "train") -> list[Game]:
    """The converted games shipped with the package (``dizco_envs/data/human``)."""
    _check_layout(layout)
    _check_split(split)
    res = resources.files(DATA_PACKAGE).joinpath(f"{layout}_{split}.json.gz")
    if not res.is_file():
        raise FileNotFoundError(f"{layout}_{split}.json.gz is missing from {DATA_PACKAGE}; "
                                f"run `python -m dizco_envs.human_data_cli`")
    return _parse(json.loads(gzip.decompress(res.read_bytes())), f"{DATA_PACKAGE}/{res.name}")


# ----------------------------------------------------------------------------- replay
@dataclass(frozen=True)
class Mismatch:
    step: int                  # index t of the joint action whose result differs
    kinds: tuple[str, ...]     # subset of MISMATCH_KINDS
    predicted: dict[str, Any]  # the engine's state after step t
    recorded: dict[str, Any]   # the recorded state after step t


@dataclass(frozen=True)
class ReplayReport:
    game_id: str
    num_steps: int
    mismatches: tuple[Mismatch, ...]

    @property
    def num_matched(self) -> int:
        return self.num_steps - len(self.mismatches)

    @property
    def match_rate(self) -> float:
        return self.num_matched / self.num_steps if self.num_steps else 1.0

    @property
    def kind_counts(self) -> dict[str, int]:
        c = Counter(k for m in self.mismatches for k in m.kinds)
        return {k: c.get(k, 0) for k in MISMATCH_KINDS}


def _canon_item(o: dict | None):
    if o is None:
        return None
    if o["name"] != "soup":
        return (o["name"],)
    return ("soup", tuple(sorted(i["name"] for i in o["_ingredients"])), int(o["cooking_tick"]))


def classify(layout: Layout, predicted: dict, recorded: dict, delivered: tuple[int, int]) -> tuple[str, ...]:
    """The MISMATCH_KINDS by which two state dicts differ (ingredients compared as multisets)."""
    kinds = set()
    for p, r in zip(predicted["players"], recorded["players"]):
        kinds.update(k for k, a, b in (("position", p["position"], r["position"]),
                                        ("orientation", p["orientation"], r["orientation"]))
                     if tuple(a) != tuple(b))
        if _canon_item(p["held_object"]) != _canon_item(r["held_object"]):
            kinds.add("held_object")
    objs = [{tuple(o["position"]): _canon_item(o) for o in d["objects"]} for d in (predicted, recorded)]
    for xy in set(objs[0]) | set(objs[1]):
        a, b = objs[0].get(xy), objs[1].get(xy)
        if a == b:
            continue
        if layout.terrain[layout.cell(*xy)] != Terrain.POT:
            kinds.add("counter_objects")
        elif a is not None and b is not None and a[:2] == b[:2]:
            kinds.add("cook_tick")
        else:
            kinds.add("pot_contents")
    if delivered[0] != delivered[1]:
        kinds.add("soups_delivered")
    return tuple(k for k in MISMATCH_KINDS if k in kinds)


def replay(game: Game) -> ReplayReport:
    """Step the engine from the start state with the recorded actions, comparing every step.

    After a mismatch the engine is re-synced to the recorded state, so each step is judged on
    its own and one server quirk is not counted again at every later step.
    """
    layout = load_layout(game.layout)
    s = from_state_dict(layout, game.start_state)
    recorded_soups = game.soups_delivered
    mismatches = []
    for t in range(game.num_steps):
        res = step(layout, s, game.joint_actions[t:t + 1].astype(np.int64))
        predicted = to_state_dict(layout, s, 0)
        engine_soups = int(res.sparse.sum()) // layout.recipe_value
        kinds = classify(layout, predicted, game.states[t + 1], (engine_soups, int(recorded_soups[t])))
        if kinds:
            mismatches.append(Mismatch(t, kinds, predicted, game.states[t + 1]))
            s = from_state_dict(layout, game.states[t + 1])
    return ReplayReport(game.game_id, game.num_steps, tuple(mismatches))
