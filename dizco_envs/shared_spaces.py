"""``SharedSpaces``: the PettingZoo space methods of an env whose agents all share one space pair.

Both of our parallel envs (Overcooked, the highway merge) give every agent the same observation
and action space; this is the one place that checks the agent name and seeds the two spaces.
Subclasses set ``possible_agents``, ``_obs_space`` and ``_act_space``.
"""
from __future__ import annotations

from gymnasium import spaces


class SharedSpaces:
    possible_agents: list[str]
    _obs_space: spaces.Space
    _act_space: spaces.Space

    def _check_agent(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; agents are {', '.join(self.possible_agents)}")

    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._act_space

    def _seed_spaces(self, seed: int) -> None:
        """Seed the observation space with ``seed`` and the action space with ``seed + 1``."""
        for i, space in enumerate((self._obs_space, self._act_space)):
            space.seed(seed + i)
