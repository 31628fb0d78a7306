"""The DiZCo agent: diffusion world model, action proposer, search and the asynchronous runtime."""
from __future__ import annotations


def __getattr__(name: str):
    # Imported lazily: the agent pulls in torch and the planning tables, the CLI need not.
    if name == "DizcoPolicy":
        from .policy import DizcoPolicy
        return DizcoPolicy
    raise AttributeError(name)


__all__ = ["DizcoPolicy"]
