"""Partner populations: a pool of fixed policies playing the partner seat of a batch of kitchens.

Each kitchen is assigned one member of the pool for a whole episode; when the episode ends
the kitchen draws a new member (uniformly, or by priority weights for MEP-style prioritized
sampling). Members are grouped per call so each acts once on all its kitchens.

Named pools (``POOLS``) say which shipped policies make a pool, so a training command names a
pool rather than listing checkpoints; ``load_population_partner`` builds one for a layout.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from dizco_envs.sb3_vec import PartnerViews

from .policy import Policy


def _takes_only(policy) -> bool:
    import inspect
    return "only" in inspect.signature(policy.act_batch).parameters


class PopulationPartner:
    """Partner function for ``PartnerVecEnv``: per-kitchen members, resampled at episode ends."""

    def __init__(self, members: Sequence[Policy], num_kitchens: int, seed: int = 0,
                 weights: Sequence[float] | None = None):
        if not members:
            raise ValueError("a population needs at least one member")
        self.members = list(members)
        self.rng = np.random.default_rng(seed)
        self.weights = None if weights is None else np.asarray(weights, float) / np.sum(weights)
        self.assignment = self._draw(num_kitchens)
        self._only = [_takes_only(m) for m in self.members]
        for k, m in enumerate(self.members):
            if hasattr(m, "seed"):
                m.seed(seed * 1000 + k)
            m.reset()

    def _draw(self, n: int) -> np.ndarray:
        return self.rng.choice(len(self.members), size=n, p=self.weights)

    def set_weights(self, weights: Sequence[float]) -> None:
        self.weights = np.asarray(weights, float) / np.sum(weights)

    def __call__(self, views: PartnerViews) -> np.ndarray:
        actions = np.zeros(len(self.assignment), np.int64)
        for k in np.unique(self.assignment):
            rows = np.flatnonzero(self.assignment == k)
            member = self.members[k]
            obs = views(member.obs_type)
            if getattr(member, "stateless", False):
                actions[rows] = member.act_batch(obs[rows])
            elif self._only[k]:
                actions[rows] = member.act_batch(obs, only=rows)[rows]
            else:
                # A stateful member keeps per-row memory: it sees every kitchen so row k stays kitchen k.
                actions[rows] = member.act_batch(obs)[rows]
        return actions

    def episode_end(self, done: np.ndarray) -> None:
        idx = np.flatnonzero(done)
        if idx.size:
            self.assignment[idx] = self._draw(idx.size)
            for m in self.members:
                if hasattr(m, "reset_rows"):
                    m.reset_rows(idx)


@dataclass(frozen=True)
class Pool:
    """A named pool: picks, from the layout's shipped policy names, those that make the pool."""

    description: str
    select: Callable[[list[str], str], list[str]]   # (shipped names, layout) -> members


def _fcp_pool(names: list[str], layout: str) -> list[str]:
    # FCP (Strouse et al. 2021): every self-play seed at its init, mid and final checkpoints.
    return sorted(n for n in names if n.startswith("sp_s"))


def _training_population(names: list[str], layout: str) -> list[str]:
    # The manifest, not a name pattern: policies shipped later (CoMeDi members, say) must not
    # change who the expert trains with unless the manifest is rewritten on purpose.
    from .registry import training_population
    return [e.name for e in training_population(layout) if e.name in names]


def _mep_members(names: list[str], layout: str) -> list[str]:
    # MEP stage 1: the final checkpoints of the members trained so far.
    return sorted(n for n in names if n.startswith("mep_s") and n[5:].isdigit())


def _mep_pool(names: list[str], layout: str) -> list[str]:
    # MEP stage 2: every member at its init, mid and final checkpoints.
    return sorted(n for n in names if n.startswith("mep_s"))


def _mep_joint_pool(names: list[str], layout: str) -> list[str]:
    # MEP trained jointly (baselines.mep_joint): every member at its init, mid and final checkpoints.
    return sorted(n for n in names if n.startswith("mep_joint_s"))


def _mep_all_pool(names: list[str], layout: str) -> list[str]:
    # Both MEP populations, trained in order and jointly, at init, mid and final.
    return _mep_pool(names, layout) + _mep_joint_pool(names, layout)


def _comedi_members(names: list[str], layout: str) -> list[str]:
    return sorted(n for n in names if n.startswith("comedi_s") and n[8:].isdigit())


def _comedi_pool(names: list[str], layout: str) -> list[str]:
    return sorted(n for n in names if n.startswith("comedi_s"))


POOLS: dict[str, Pool] = {
    "comedi_members": Pool("CoMeDi members' final checkpoints (cross-play minimisation)", _comedi_members),
    "comedi_pool": Pool("CoMeDi members at init, mid and final (best-response partners)", _comedi_pool),
    "mep_members": Pool("MEP members' final checkpoints (stage 1 entropy bonus)", _mep_members),
    "mep_pool": Pool("MEP members at init, mid and final (stage 2 partners)", _mep_pool),
    "mep_joint_pool": Pool("jointly trained MEP members at init, mid and final (stage 2 partners)", _mep_joint_pool),
    "mep_all_pool": Pool("MEP members trained in order and jointly, at init, mid and final", _mep_all_pool),
    "fcp_pool": Pool("self-play seeds at init, mid and final checkpoints", _fcp_pool),
    "bc_train": Pool("the BC policy of the train split of the human data", lambda names, layout: ["bc_train"]),
    "training_population": Pool("the whole training population of the manifest", _training_population),
}


def member_index(name: str) -> int:
    """k of a population member's name ``<family>_s<k>`` (its place in the training order)."""
    match = re.fullmatch(r".+_s(\d+)", name)
    if not match:
        raise ValueError(f"{name!r} is not a population member name (<family>_s<k>)")
    return int(match.group(1))


def pool_names(pool: str, layout: str, before: str = "") -> list[str]:
    """The shipped policy names in ``pool`` on ``layout`` (never the held-out human proxy).

    ``before``: only the members trained before that member (lower k). A member's objective is
    against the members before it, so a rebuild must not see later ones that happen to be shipped.
    """
    from .registry import HELD_OUT, available
    if pool not in POOLS:
        raise ValueError(f"unknown pool {pool!r}; valid pools: {', '.join(POOLS)}")
    names = POOLS[pool].select(available(layout), layout)
    if before:
        k = member_index(before)
        names = [n for n in names if member_index(n) < k]
    if any(n in HELD_OUT for n in names):
        raise ValueError(f"held-out partners {HELD_OUT} never join a training pool")
    return names


def pool_members(pool: str, layout: str, before: str = "") -> list[Policy]:
    from .registry import load
    return [load(n, layout=layout) for n in pool_names(pool, layout, before)]


def load_population_partner(pool: str, layout: str, num_kitchens: int, seed: int = 0) -> PopulationPartner:
    members = pool_members(pool, layout)
    if not members:
        raise ValueError(f"pool {pool!r} is empty on layout {layout!r}: train its members first")
    return PopulationPartner(members, num_kitchens, seed=seed)
