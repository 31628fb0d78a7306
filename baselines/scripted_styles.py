"""The scripted partners' styles: what each cooks, what it does first, how it errs.

Why a module of its own: the table is what the registry lists (``scripted_<name>``) and what a
reader looks up to know a partner; ``baselines.scripted`` is how any style plays.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from types import MappingProxyType

from dizco_envs.overcooked.constants import Obj


class Task(Enum):
    """What a player with empty hands can set out to do."""

    FETCH_SOUP = "fetch a ready soup left on a counter"
    FILL = "fetch an ingredient for a pot"
    PLATE = "fetch a dish for a cooking or ready soup"


@dataclass(frozen=True)
class ScriptedStyle:
    """The knobs that make a style: what it cooks, what it does first, how it errs."""

    name: str
    summary: str
    ingredients: tuple[Obj, ...] = (Obj.ONION, Obj.TOMATO)    # preference order, where pots accept it
    priorities: tuple[Task, ...] = (Task.FETCH_SOUP, Task.FILL, Task.PLATE)
    passes_items: bool = False          # drop ingredients and dishes on central counters for the partner
    random_action_prob: float = 0.0     # chance per step of a uniformly random action
    idle_start_prob: float = 0.0        # chance per step of starting an idle spell
    idle_steps: tuple[int, int] = (0, 0)   # length range (inclusive) of an idle spell
    # Wait exactly STEADY_WAIT steps for a partner in the way instead of a random 1..MAX_WAIT. Why:
    # a learner imitating a style copies its random choices as noise (the DiZCo proposer's first
    # action is onion_first's in 81% of windows with the partner within 2 cells, 98% otherwise:
    # benchmarks.proposer_agreement). Imitating the steady style did not make DiZCo play better
    # (docs/agent_results.md), so the shipped models learn from the plain ones. The step aside after a collision
    # stays random: made deterministic too (the first free move), onion_first lost 16.4 +- 6.6
    # over multi-strategy's training partners, locked with some of them.
    steady: bool = False
    # With nothing to do, step away from a partner that has stood beside it for YIELD_STEPS. Why:
    # in the one-cell side corridors of counter circuit a player waiting for the serving window or
    # the dish dispenser (whose only access cell the partner stands on) and a partner trying to pass
    # through the player's cell wait for each other for the rest of the episode.
    yields: bool = False


SCRIPTED_STYLES: MappingProxyType[str, ScriptedStyle] = MappingProxyType({s.name: s for s in (
    ScriptedStyle("onion_first", "fills pots with onions, then fetches dishes and serves"),
    ScriptedStyle("tomato_first", "fills pots with tomatoes where there is a tomato dispenser, else onions",
                  ingredients=(Obj.TOMATO, Obj.ONION)),
    ScriptedStyle("dish_runner", "fetches dishes and serves; fills pots only when nothing cooks",
                  priorities=(Task.FETCH_SOUP, Task.PLATE, Task.FILL)),
    ScriptedStyle("counter_passer", "hands ingredients and dishes over the central counters, "
                  "and uses what the partner left there", passes_items=True),
    ScriptedStyle("onion_first_steady", "onion_first, waiting a fixed time for a partner in its way", steady=True),
    ScriptedStyle("counter_passer_steady", "counter_passer, waiting a fixed time for a partner in its way",
                  passes_items=True, steady=True),
    ScriptedStyle("onion_first_yielding", "onion_first, stepping out of a stuck partner's way when idle",
                  yields=True),
    ScriptedStyle("counter_passer_yielding", "counter_passer, stepping out of a stuck partner's way when idle",
                  passes_items=True, yields=True),
    ScriptedStyle("lazy", "a cook that stands idle about half of the time",
                  idle_start_prob=0.15, idle_steps=(4, 12)),
    ScriptedStyle("noisy", "a competent cook that acts at random 30% of the time", random_action_prob=0.3),
    # Held out of every training population (see registry.HELD_OUT): an evaluation partner that
    # pauses and slips like the 2019 human players (about half of their recorded actions are STAY).
    ScriptedStyle("human_like", "held out: a cook that pauses often and sometimes slips",
                  random_action_prob=0.1, idle_start_prob=0.1, idle_steps=(2, 6)),
)})
