"""MEP stage 1 trained jointly: the members learn together, round by round, from scratch.

Trained one after another (``baselines.mep``), each member's population-entropy bonus is
against earlier members that already cook, so a newcomer is paid for every action they do not
take before it has found a soup of its own: on counter circuit later members learnt nothing
(docs/agent_results.md). MEP proper (Zhao et al. 2023) trains the members together, so early on every member
is near uniform and the bonus is level; it only starts to separate conventions once they exist.

Here the K members (``PPOConfig.entropy_peers``, names ``<prefix>_s<k>``) train in rounds of
``round_steps`` learner samples each. In round r every member learns against the frozen
policies its peers had at the end of round r - 1 (their init policies in round 0) plus its own
live policy, so the bonus is ``alpha * -log mean_k pi_k(a|s)`` over the whole population, as in
MEP. Because a round only reads the previous round's snapshots, the members of a round are
independent of each other, so ``workers`` processes can train them in parallel.

Member k's seed is ``seed + k - k_self`` of whichever member's config is given, so every
member's recorded command rebuilds the whole population. Resumable: a member's run directory
holds its SB3 model, and ``peer_<r>`` actors (its policy after round r - 1) are what the others
read; rerunning continues from the last finished round.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

from . import ppo
from .neural import NeuralPolicy, load_actor
from .populations import member_index
from .ppo import PPOConfig


def group(cfg: PPOConfig) -> list[PPOConfig]:
    """The configs of every member trained together with ``cfg`` (``cfg`` among them)."""
    if cfg.name not in cfg.entropy_peers:
        raise ValueError(f"--entropy-peers {' '.join(cfg.entropy_peers)} must include the member itself ({cfg.name!r})")
    if len(set(cfg.entropy_peers)) != len(cfg.entropy_peers) or len(cfg.entropy_peers) < 2:
        raise ValueError(f"--entropy-peers needs two or more distinct members, got {list(cfg.entropy_peers)}")
    if cfg.round_steps <= 0:
        raise ValueError(f"--round-steps must be positive, got {cfg.round_steps}")
    k_self = member_index(cfg.name)
    return [replace(cfg, name=p, seed=cfg.seed + member_index(p) - k_self) for p in cfg.entropy_peers]


def rounds(cfg: PPOConfig) -> int:
    return -(-cfg.total_steps // cfg.round_steps)


def peer_stem(cfg: PPOConfig, r: int) -> Path:
    """Where a member's policy at the start of round ``r`` is kept for its peers to read."""
    return ppo.RUNS / cfg.layout / cfg.name / f"peer_{r}"


def peers_at(cfg: PPOConfig, r: int) -> list[NeuralPolicy]:
    """The other members' frozen policies at the start of round ``r``."""
    out = []
    for other in group(cfg):
        if other.name != cfg.name:
            actor, meta = load_actor(peer_stem(other, r), layout=cfg.layout)
            out.append(NeuralPolicy(actor, meta))
    return out


def _train_round(cfg: PPOConfig, r: int) -> None:
    """Member ``cfg`` through round ``r`` (r = -1: just its init policy); writes ``peer_{r + 1}``."""
    if peer_stem(cfg, r + 1).with_suffix(".json").exists():
        return                                          # finished before an interruption
    until = 0 if r < 0 else min((r + 1) * cfg.round_steps, cfg.total_steps)
    peers = [] if r < 0 else peers_at(cfg, r)
    ppo.train(cfg, until=until, entropy_members=peers, current=peer_stem(cfg, r + 1))


def train_jointly(cfg: PPOConfig, workers: int = 1) -> Path:
    """Train the whole population of ``cfg`` round by round; returns ``cfg``'s exported checkpoint."""
    from tqdm import tqdm
    members = group(cfg)
    steps = tqdm(range(-1, rounds(cfg)), desc=f"{cfg.layout}/{cfg.entropy_peers[0]}.. rounds", unit="round")
    if workers <= 1:
        for r in steps:
            for m in members:
                _train_round(m, r)
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            for r in steps:
                for job in [pool.submit(_train_round, m, r) for m in members]:
                    job.result()                        # re-raises a member's failure here
    return ppo.CHECKPOINTS / cfg.layout / cfg.name
