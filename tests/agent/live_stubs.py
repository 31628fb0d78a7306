"""Stubs shared by the live-play tests: a fast game, slow planners, scripted keys, a test server."""
from __future__ import annotations

import asyncio
import json
import time

from aiohttp.test_utils import TestClient

from dizco_agent.live.server import ServerConfig, create_app
from dizco_agent.live.session import GameConfig
from dizco_agent.runtime import AgentRuntime
from dizco_agent.runtime_config import RuntimeConfig

FAST = GameConfig(horizon=12, fps=60.0)


def slow_runtime(delay: float = 0.3, plan=(3, 3, 2, 2)) -> AgentRuntime:
    def planner(obs):
        time.sleep(delay)
        return list(plan)
    return AgentRuntime(planner, RuntimeConfig(queue_size=8, replan_threshold=2))


class Scripted:
    """A stub human: a fixed cycle of keys."""

    def __init__(self, keys=(2, 0, 5, 3, 1, 5, 4)):
        self.keys, self.i = keys, 0

    def next(self) -> int:
        self.i += 1
        return self.keys[self.i % len(self.keys)]


class Const:
    name, obs_type = "const", "lossless"

    def __init__(self, a):
        self.a = a

    def act(self, obs):
        return self.a


class Broken:
    name, obs_type = "broken", "lossless"

    def act(self, obs):
        raise RuntimeError("boom")


def app(config: ServerConfig = ServerConfig(game=FAST, partner="stub"), factory=None):
    return create_app(config, factory or (lambda agent, seed: Const(4)))


async def play(client: TestClient, keys=(2, 0, 5), start: bool = True) -> tuple[dict, list[dict]]:
    """Connect, start, press keys on every state frame; returns (hello, later messages)."""
    ws = await client.ws_connect("/ws")
    hello = await ws.receive_json(timeout=5)
    if start:
        await ws.send_json({"type": "start"})
    msgs = []
    async for m in ws:
        d = json.loads(m.data)
        msgs.append(d)
        if d["type"] == "state":
            await ws.send_json({"type": "action", "action": keys[len(msgs) % len(keys)]})
    return hello, msgs


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))
