"""The deterministic reward R(s, s') on pairs of (possibly imagined) lossless states.

Why: the planner scores trajectories imagined by the world model (Algorithm 1, line 9), which
exist only as planes: no engine state, no reward signal. Overcooked's team reward is the order
value of every soup delivered, and a delivery is visible in two consecutive frames:

- in ``s`` a player holds a finished soup (``soup_done`` with ``onions_in_soup`` /
  ``tomatoes_in_soup`` at the player's own cell: players stand on floor, and an object on a
  player's cell is in that player's hands) and faces a serving cell;
- in ``s'`` the same player stands on the same cell with empty hands (no object plane lit there).

Under the real rules that is exactly a delivery: facing a serving window, a held soup can only
leave the hands by being served (putting down needs a counter). The value is the layout's order
value of the soup's contents (20 for any 3-onion soup in the shipped layouts, 0 for a soup that
matches no order), so R(s_t, s_{t+1}) equals the engine's team reward on real transitions. Both
players are checked, so two deliveries in one step count twice.

Noisy planes are read as ``decode`` reads them: player cells and facings by argmax, binary
planes by a 0.5 threshold, counts by rounding (clamped to 0..3).

Optional shaping (``RewardConfig.shaping_weight``, default 0, so R is the plain team reward):
``weight * (potting * ingredients added to pots + soup_pickup * soups taken out of pots)``,
read per pot cell from the count planes. It is approximate by design (a soup picked up and an
ingredient potted into the same pot in one step count as nothing) and is meant to break ties
between plans that deliver nothing within the horizon - with the shipped world model that is
nearly every plan, so the planner turns it on (``PlannerConfig.reward_shaping``, 1 by default).
Two pick-up terms join it when their weights are non-zero (``PlannerConfig.pickup_shaping``,
off by default), both read at each chef's cell, counted when the hands go from empty to holding:

- ``dish_pickup`` per dish picked up while more pots hold a soup (cooking or done) than chefs
  hold dishes - the reference shaping's condition for its dish reward;
- ``ingredient_pickup`` per onion or tomato picked up while the idle pots have more free slots
  than the chefs hold ingredients (no reference term: the commonest useful step, and the one
  the potting reward pays only several steps later).

``trajectory_return(..., discount)`` weights step k's reward by ``discount ** k``
(``PlannerConfig.discount``, 1 by default: the plain sum).

Shapes: frames are dynamic planes (..., 20, W, H) in DYNAMIC_CHANNELS order (what the world
model generates); ``trajectory_return`` takes s0 as (B, W, H, 26) full or (B, 20, W, H) dynamic
planes and futures (B, H, 20, W, H). Torch tensors are accepted and moved to numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dizco_envs.overcooked.constants import (DISH_PICKUP_REWARD, MAX_INGREDIENTS, PLACEMENT_IN_POT_REW,
                                             SOUP_PICKUP_REWARD, Terrain)
from dizco_envs.overcooked.layouts import Layout, load_layout
from dizco_envs.overcooked.lossless import CHANNELS, NUM_CHANNELS

from ..config import DYNAMIC_CHANNELS
from ..dataset import dynamic_planes

_D = {name: DYNAMIC_CHANNELS.index(i) for i, name in enumerate(CHANNELS) if i in DYNAMIC_CHANNELS}
_LOC = (_D["player_i_loc"], _D["player_j_loc"])
_ORIENT = (_D["player_i_orientation_0"], _D["player_j_orientation_0"])   # first of 4 planes each
_IDLE = (_D["onions_in_pot"], _D["tomatoes_in_pot"])
_SOUP = (_D["onions_in_soup"], _D["tomatoes_in_soup"])
_DONE = _D["soup_done"]
_HELD_BINARY = (_D["soup_done"], _D["dishes"], _D["onions"], _D["tomatoes"])
_DISH = _D["dishes"]
_INGREDIENT = (_D["onions"], _D["tomatoes"])
THRESHOLD = 0.5
# The ingredient pick-up term's weight when on: a third of the potting reward it leads to.
INGREDIENT_PICKUP = 1.0


@dataclass(frozen=True)
class RewardConfig:
    shaping_weight: float = 0.0           # 0: R is exactly the team (delivery) reward
    potting: float = float(PLACEMENT_IN_POT_REW)
    soup_pickup: float = float(SOUP_PICKUP_REWARD)
    dish_pickup: float = 0.0              # the reference's DISH_PICKUP_REWARD (3) when on
    ingredient_pickup: float = 0.0


def _numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().float().cpu().numpy()
    return np.asarray(x, np.float32)


def _count(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), 0, MAX_INGREDIENTS).astype(np.int64)


class PlaneReward:
    """R(s, s') for one layout, vectorized over any leading batch dimensions."""

    def __init__(self, layout: str | Layout, cfg: RewardConfig = RewardConfig()):
        self.layout = load_layout(layout) if isinstance(layout, str) else layout
        self.cfg = cfg
        lay = self.layout
        self._serving_ahead = lay.terrain[lay.facing_cell] == Terrain.SERVING   # (N, 4)
        self._floor = lay.terrain == Terrain.FLOOR
        self._pots = lay.pot_cells

    def _flat(self, x) -> tuple[np.ndarray, tuple[int, ...]]:
        x = _numpy(x)
        want = (len(DYNAMIC_CHANNELS), self.layout.width, self.layout.height)
        if x.shape[-3:] != want:
            raise ValueError(f"frames must end with {want} (dynamic planes), got {x.shape}")
        lead = x.shape[:-3]
        return x.reshape(-1, want[0], self.layout.num_cells), lead

    def deliveries(self, prev, nxt) -> np.ndarray:
        """(..., 2) value delivered by each seat (ego, partner) between ``prev`` and ``nxt``."""
        s, lead = self._flat(prev)
        s2, lead2 = self._flat(nxt)
        if lead != lead2:
            raise ValueError(f"prev and next frames differ in batch shape: {lead} vs {lead2}")
        m = np.arange(s.shape[0])
        out = np.zeros((s.shape[0], 2), np.float32)
        for k in range(2):
            pos = s[:, _LOC[k]].argmax(axis=1)
            facing = s[m[:, None], _ORIENT[k] + np.arange(4), pos[:, None]].argmax(axis=1)
            onions, tomatoes = _count(s[m, _SOUP[0], pos]), _count(s[m, _SOUP[1], pos])
            holds_soup = (s[m, _DONE, pos] > THRESHOLD) & (onions + tomatoes > 0) & self._floor[pos]
            pos2 = s2[:, _LOC[k]].argmax(axis=1)
            lit = (s2[m[:, None], np.array(_HELD_BINARY), pos2[:, None]] > THRESHOLD).any(axis=1)
            counts = sum(_count(s2[m, c, pos2]) for c in _IDLE + _SOUP)
            empty = ~lit & (counts == 0) & (pos2 == pos)
            done = holds_soup & self._serving_ahead[pos, facing] & empty
            value = self.layout.order_value[onions, np.minimum(tomatoes, MAX_INGREDIENTS - onions)]
            out[:, k] = np.where(done, value, 0)
        return out.reshape(lead + (2,))

    def shaping(self, prev, nxt) -> np.ndarray:
        """(...,) unweighted shaping: potting reward per ingredient potted + pickup reward per soup."""
        s, lead = self._flat(prev)
        s2, _ = self._flat(nxt)
        pots = self._pots

        def in_pot(x):
            return sum(_count(x[:, c][:, pots]) for c in _IDLE + _SOUP)

        potted = np.maximum(in_pot(s2) - in_pot(s), 0).sum(axis=1)
        picked = ((s[:, _DONE][:, pots] > THRESHOLD) & (in_pot(s2) == 0)).sum(axis=1)
        out = self.cfg.potting * potted + self.cfg.soup_pickup * picked
        if self.cfg.dish_pickup or self.cfg.ingredient_pickup:
            out = out + self._pickups(s, s2)
        return out.astype(np.float32).reshape(lead)

    def _pickups(self, s: np.ndarray, s2: np.ndarray) -> np.ndarray:
        """(B,) weighted dish and ingredient pick-ups between flat frames ``s`` -> ``s2`` (module doc)."""
        m, pots = np.arange(s.shape[0]), self._pots
        soups = soups_in_pot(s, pots).sum(axis=1)
        idle = sum(_count(s[:, c][:, pots]) for c in _IDLE)
        free = np.where(soups_in_pot(s, pots), 0, MAX_INGREDIENTS - idle).sum(axis=1)
        pos = [s[:, _LOC[k]].argmax(axis=1) for k in range(2)]
        holds = [[s[m, c, pos[k]] > THRESHOLD for c in (_DISH,) + _INGREDIENT] for k in range(2)]
        dishes_held = sum(h[0] for h in holds)
        ingredients_held = sum(h[1] | h[2] for h in holds)
        out = np.zeros(s.shape[0], np.float32)
        for k in range(2):
            p, p2 = pos[k], s2[:, _LOC[k]].argmax(axis=1)
            empty = ~(s[m[:, None], np.array(_HELD_BINARY), p[:, None]] > THRESHOLD).any(axis=1) & \
                (sum(_count(s[m, c, p]) for c in _IDLE + _SOUP) == 0)
            got_dish = empty & (p2 == p) & (s2[m, _DISH, p2] > THRESHOLD)
            got_ingredient = empty & (p2 == p) & ((s2[m, _INGREDIENT[0], p2] > THRESHOLD)
                                                  | (s2[m, _INGREDIENT[1], p2] > THRESHOLD))
            out += self.cfg.dish_pickup * (got_dish & (soups > dishes_held))
            out += self.cfg.ingredient_pickup * (got_ingredient & (free > ingredients_held))
        return out

    def __call__(self, prev, nxt) -> np.ndarray:
        """(...,) R(prev, nxt): team delivery reward, plus the weighted shaping when enabled."""
        r = self.deliveries(prev, nxt).sum(axis=-1)
        if self.cfg.shaping_weight:
            r = r + self.cfg.shaping_weight * self.shaping(prev, nxt)
        return r

    def step_rewards(self, s0, futures) -> np.ndarray:
        """(B, H) R(tau_k, tau_{k+1}) for k < H, with tau_0 = s0 and tau_1..H = futures.

        ``s0`` (B, W, H, 26) full planes or (B, 20, W, H) dynamic; ``futures`` (B, H, 20, W, H).
        """
        s0, fut = _numpy(s0), _numpy(futures)
        if s0.shape[-3:] == (self.layout.width, self.layout.height, NUM_CHANNELS):
            s0 = dynamic_planes(s0)
        if fut.ndim != 5 or s0.shape != fut.shape[:1] + fut.shape[2:]:
            raise ValueError(f"s0 {s0.shape} and futures {fut.shape} do not fit (B, H, 20, W, H)")
        frames = np.concatenate([s0[:, None], fut], axis=1)
        return self(frames[:, :-1], frames[:, 1:])

    def trajectory_return(self, s0, futures, discount: float = 1.0) -> np.ndarray:
        """(B,) the sum of ``step_rewards``, step k weighted by ``discount ** k``: what the search ranks by."""
        return discounted_sum(self.step_rewards(s0, futures), discount)


def planner_reward(planner) -> RewardConfig:
    """The R a ``PlannerConfig`` asks for (its ``reward_shaping`` weight and ``pickup_shaping``)."""
    on = bool(planner.pickup_shaping)
    return RewardConfig(shaping_weight=planner.reward_shaping, dish_pickup=float(DISH_PICKUP_REWARD) if on else 0.0,
                        ingredient_pickup=INGREDIENT_PICKUP if on else 0.0)


def discounted_sum(step_rewards: np.ndarray, discount: float = 1.0) -> np.ndarray:
    """(B,) sum over k of ``discount ** k * step_rewards[:, k]`` for (B, H) rewards."""
    if not 0.0 < discount <= 1.0:
        raise ValueError(f"discount must be in (0, 1], got {discount}")
    if discount == 1.0:
        return step_rewards.sum(axis=1)
    weights = discount ** np.arange(step_rewards.shape[1], dtype=np.float64)
    return (step_rewards * weights).sum(axis=1).astype(np.float32)


def soups_in_pot(s: np.ndarray, pots: np.ndarray) -> np.ndarray:
    """(B, P) whether each pot of flat dynamic frames ``s`` (B, 20, N) holds a soup (cooking or done)."""
    return sum(_count(s[:, c][:, pots]) for c in _SOUP) > 0
