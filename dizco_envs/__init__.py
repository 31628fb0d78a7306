"""Worlds for zero-shot coordination: Overcooked and the highway merge, as PettingZoo envs."""
