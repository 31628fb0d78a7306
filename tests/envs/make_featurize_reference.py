"""Make ``data/featurize_reference.json.gz``: varied kitchen states and the reference features.

The reference featurizer (overcooked_ai 1.1.0) needs numpy<2, so this runs in two phases,
each in its own virtualenv, from the repository root:

1. ``generate`` (project venv): states from our engine, random and goal-directed rollouts on
   both shipped layouts and a test-only split kitchen (unreachable targets, tied distances),
   plus perturbed copies (random hands, counters, pots) and one state per (cell, facing) of
   player 0, so that every feature sees every case; written to the data file without features.
2. ``featurize`` (a venv with ``overcooked_ai==1.1.0`` and numpy<2): reads the data file,
   builds each layout's reference MDP and ``MediumLevelActionManager(mdp, NO_COUNTERS_PARAMS)``
   (the default of ``OvercookedEnv``), and stores ``featurize_state(state, mlam, num_pots=2)``.

    PYTHONPATH=. python tests/envs/make_featurize_reference.py generate
    REF_VENV/bin/python tests/envs/make_featurize_reference.py featurize

or both at once: ``PYTHONPATH=. python tests/envs/make_featurize_reference.py all --ref-python
REF_VENV/bin/python``. Phase 2 imports nothing from this project; the file carries the grids.
"""
from __future__ import annotations

import argparse
import gzip
import json
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # phase 2 runs where the project cannot be imported
    import numpy as np

    from dizco_envs.overcooked.layouts import Layout
    from dizco_envs.overcooked.state import EngineState

DATA = Path(__file__).parent / "data" / "featurize_reference.json.gz"
LAYOUTS = {"counter_circuit": "counter_circuit_o_1order", "multi_strategy": None}   # reference layout file
# A test-only kitchen split by a counter wall, with mirror-image pots and onion dispensers: it
# exercises what the shipped layouts cannot, unreachable targets and ties between targets.
SPLIT_KITCHEN = {
    "grid": ["XPXPXXXXX",
             "X   X   S",
             "D 1 X 2 X",
             "XOXOXXTXX"],
    "orders": [["onion"] * 3, ["tomato"] * 3],
}


def _write(payload: dict) -> None:
    DATA.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(DATA, "wt", encoding="utf-8", compresslevel=9) as f:
        json.dump(payload, f, separators=(",", ":"))


def _read() -> dict:
    with gzip.open(DATA, "rt", encoding="utf-8") as f:
        return json.load(f)


# ---------------------------------------------------------------- phase 1: our engine

def _policy(layout: Layout, s: EngineState, rng: np.random.Generator, noise: float) -> np.ndarray:
    """(B, 2) actions: head for a useful cell (ingredient -> pot, dish -> soup, soup -> window)."""
    import numpy as np

    from dizco_envs.overcooked.constants import Action, Obj, Terrain
    from dizco_envs.overcooked.featurize import UNREACHABLE, feature_tables

    goal = feature_tables(layout).goal_dist
    pots, counters = layout.pot_cells, layout.counter_cells
    out = rng.integers(6, size=(s.num_envs, 2))
    for b in range(s.num_envs):
        empty = [c for c in counters if s.obj[b, c] == Obj.NONE]
        loose = [c for c in counters if s.obj[b, c] != Obj.NONE]
        for p in range(2):
            if rng.random() < noise:
                continue
            held = s.held[b, p]
            if held in (Obj.ONION, Obj.TOMATO):
                open_pots = [c for c in pots if s.tick[b, c] < 0 and s.ings[b, c, 2] == 0]
                targets = open_pots if open_pots and rng.random() > 0.15 else empty
            elif held == Obj.DISH:
                targets = [c for c in pots if s.tick[b, c] >= 0] or empty
            elif held == Obj.SOUP:
                targets = empty if rng.random() < 0.15 else list(layout.cells_of(Terrain.SERVING))
            elif loose and rng.random() < 0.3:
                targets = loose
            else:
                kinds = [Terrain.ONION_DISPENSER, Terrain.TOMATO_DISPENSER]
                if (s.tick[b, pots] >= 0).any() or rng.random() < 0.1:
                    kinds.append(Terrain.DISH_DISPENSER)
                targets = [int(c) for c in np.flatnonzero(np.isin(layout.terrain, kinds))]
            node = s.pos[b, p] * 4 + s.facing[b, p]
            targets = [t for t in targets if goal[node, t] < UNREACHABLE]
            if not targets:
                continue
            t = min(targets, key=lambda c: (goal[node, c], rng.random()))
            if goal[node, t] == 0:
                out[b, p] = Action.INTERACT
                continue
            nxt = [goal[layout.move_table[s.pos[b, p], a] * 4 + a, t] for a in range(4)]
            out[b, p] = int(np.argmin(nxt))
    return out


def _perturb(layout: Layout, s: EngineState, rng: np.random.Generator) -> None:
    """Scramble kitchen 0 of ``s`` in place: hands, counters, pots and positions, all valid."""
    import numpy as np

    from dizco_envs.overcooked.constants import Obj, Terrain

    floor = np.flatnonzero(layout.terrain == Terrain.FLOOR)
    if rng.random() < 0.5:
        s.pos[0] = rng.choice(floor, size=2, replace=False)
        s.facing[0] = rng.integers(4, size=2)

    def soup_slots(n: int) -> np.ndarray:
        slots = np.zeros(3, np.int8)
        slots[:n] = rng.choice([Obj.ONION, Obj.TOMATO], size=n)
        return slots

    kinds = [Obj.NONE, Obj.ONION, Obj.TOMATO, Obj.DISH, Obj.SOUP]
    for p in range(2):
        code = kinds[rng.integers(5)]
        s.held[0, p], s.held_ings[0, p], s.held_tick[0, p] = code, 0, -1
        if code == Obj.SOUP:
            s.held_ings[0, p], s.held_tick[0, p] = soup_slots(3), layout.cook_time
    for c in layout.counter_cells:
        if rng.random() < 0.3:
            code = kinds[rng.integers(5)]
            s.obj[0, c], s.ings[0, c], s.tick[0, c] = code, 0, -1
            if code == Obj.SOUP:
                s.ings[0, c], s.tick[0, c] = soup_slots(3), layout.cook_time
    for c in layout.pot_cells:
        n = int(rng.integers(0, 4))
        s.obj[0, c], s.ings[0, c], s.tick[0, c] = (Obj.SOUP if n else Obj.NONE), soup_slots(n), -1
        if n == 3 and rng.random() < 0.8:
            s.tick[0, c] = rng.integers(0, layout.cook_time + 1)


def _sweep(layout: Layout, s: EngineState, rng: np.random.Generator) -> list[EngineState]:
    """One scrambled copy of ``s`` per (floor cell, facing) of player 0, so every motion state is seen."""
    import numpy as np

    from dizco_envs.overcooked.constants import Terrain

    floor = np.flatnonzero(layout.terrain == Terrain.FLOOR)
    out = []
    for cell in floor:
        for facing in range(4):
            t = s.copy()
            _perturb(layout, t, rng)
            t.pos[0] = cell, rng.choice(floor[floor != cell])
            t.facing[0] = facing, rng.integers(4)
            out.append(t)
    return out


def generate(seed: int = 0) -> None:
    import numpy as np

    from dizco_envs.overcooked.engine import step
    from dizco_envs.overcooked.layouts import layout_from_grid, load_layout
    from dizco_envs.overcooked.state import EngineState
    from dizco_envs.overcooked.state_dict import to_state_dict

    rng = np.random.default_rng(seed)
    records, layouts = [], {}
    for name in [*LAYOUTS, "split_kitchen"]:
        layout = (layout_from_grid(name, SPLIT_KITCHEN["grid"], SPLIT_KITCHEN["orders"])
                  if name == "split_kitchen" else load_layout(name))
        layouts[name] = {"grid": list(layout.grid), "orders": [["onion"] * no + ["tomato"] * nt
                                                               for no, nt in layout.orders]}
        sampled = []
        for noise, steps, every in [(1.0, 200, 10)] * 2 + [(0.1, 400, 6)] * 4:
            s = EngineState.initial(layout)
            for t in range(steps):
                step(layout, s, _policy(layout, s, rng, noise))
                if t % every == every - 1:
                    sampled.append(s.copy())
        for _ in range(60):
            s = sampled[int(rng.integers(len(sampled)))].copy()
            _perturb(layout, s, rng)
            sampled.append(s)
        sampled += _sweep(layout, sampled[-1], rng)
        records += [{"layout": name, "state": to_state_dict(layout, s)} for s in sampled]
    _write({"layouts": layouts, "records": records})
    print(f"wrote {len(records)} states to {DATA}")


# ---------------------------------------------------------------- phase 2: the reference

def featurize() -> None:
    from overcooked_ai_py.mdp.overcooked_mdp import OvercookedGridworld, OvercookedState
    from overcooked_ai_py.planning.planners import NO_COUNTERS_PARAMS, MediumLevelActionManager

    payload = _read()
    for name, spec in payload["layouts"].items():
        orders = [{"ingredients": o} for o in spec["orders"]]
        if LAYOUTS.get(name):
            mdp = OvercookedGridworld.from_layout_name(LAYOUTS[name])
            ours = [[" " if ch.isdigit() else ch for ch in row] for row in spec["grid"]]
            assert [list(r) for r in mdp.terrain_mtx] == ours, f"{name}: reference grid differs"
        else:
            mdp = OvercookedGridworld.from_grid(spec["grid"], base_layout_params={
                "start_all_orders": orders, "layout_name": name})
        mlam = MediumLevelActionManager(mdp, NO_COUNTERS_PARAMS)
        for rec in payload["records"]:
            if rec["layout"] == name:
                state = OvercookedState.from_dict(rec["state"])
                feats = mdp.featurize_state(state, mlam, num_pots=2)
                assert all(float(v).is_integer() for f in feats for v in f), "features are whole numbers"
                rec["features"] = [[int(v) for v in f] for f in feats]
    _write(payload)
    print(f"featurized {len(payload['records'])} states in {DATA}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("phase", choices=["generate", "featurize", "all"])
    parser.add_argument("--ref-python", help="python of the reference venv (phase 'all')")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.phase == "all" and not args.ref_python:
        parser.error("phase 'all' needs --ref-python")
    if args.phase in ("generate", "all"):
        generate(args.seed)
    if args.phase == "featurize":
        featurize()
    if args.phase == "all":
        subprocess.run([args.ref_python, __file__, "featurize"], check=True)


if __name__ == "__main__":
    sys.exit(main())
