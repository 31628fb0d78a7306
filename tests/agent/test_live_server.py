"""Live play, server side: sessions that never wait on the agent, the websocket protocol, recording."""
from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np
import pytest
from aiohttp.test_utils import TestClient, TestServer

from dizco_agent.config import RuntimeConfig
from dizco_agent.live import cli, partners
from dizco_agent.live.recording import RecordingError, compact_state, load_recorded, make_game, save_game
from dizco_agent.live.server import (MAX_BAD_MESSAGES, STATE, ProtocolError, ServerConfig, create_app,
                                     parse_message)
from dizco_agent.live.session import DirectSeat, GameConfig, GameSession, RuntimeSeat, make_seat
from dizco_agent.runtime import AgentRuntime
from dizco_envs.human_data import read_games, replay
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.state_dict import from_state_dict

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


# ----------------------------------------------------------------------------- sessions
def test_session_ticks_at_once_with_a_slow_planner():
    release = threading.Event()

    def stuck_planner(obs):   # plans only when released: however long the game waits, it gets nothing
        release.wait(10)
        return [3, 3, 2, 2]

    rt = AgentRuntime(stuck_planner, RuntimeConfig(queue_size=8, replan_threshold=2))
    # A 200 ms budget: far under the planner's 10 s, and above what a loaded machine's scheduler
    # may add to one call (at 20 ms this failed with two training jobs on the 2 cores).
    s = GameSession(GameConfig(horizon=15, agent_budget_ms=200.0), make_seat(rt), "slow")
    s.start()
    human = Scripted()
    while not s.done:
        s.press(human.next())
        s.tick()
    release.set()
    assert s.timestep == 15 and s.ended == "finished" and s.slow_ticks == 0
    assert max(s.agent_ms) < 100
    assert rt.stats.underruns == 15   # no plan had landed: every tick fell back to STAY
    assert all(a == 4 for _, a in s.joint_actions)
    assert [h for h, _ in s.joint_actions] == [Scripted().keys[i % 7] for i in range(1, 16)]
    rt.wait(5)
    assert rt.stats.plans == 1 and s.summary()["agent"]["underruns"] == 15


def test_latest_key_wins_and_an_unpressed_tick_is_stay():
    s = GameSession(GameConfig(horizon=5), DirectSeat(_Const(4)), "stay")
    s.start()
    s.press(0)
    s.press(2)
    s.tick()
    s.tick()
    assert [h for h, _ in s.joint_actions] == [2, 4]
    with pytest.raises(ValueError):
        s.press(6)
    s = GameSession(GameConfig(horizon=3, human_seat="player_1"), DirectSeat(_Const(5)), "interact")
    s.start()
    s.press(1)
    s.tick()
    assert s.joint_actions == [(5, 1)] and s.hello()["human_index"] == 1   # (player_0, player_1)


class _Const:
    name, obs_type = "const", "lossless"

    def __init__(self, a):
        self.a = a

    def act(self, obs):
        return self.a


class _Broken:
    name, obs_type = "broken", "lossless"

    def act(self, obs):
        raise RuntimeError("boom")


def test_failing_policy_and_planner_fall_back_to_stay():
    for seat in (DirectSeat(_Broken()), make_seat(AgentRuntime(lambda obs: 1 / 0))):
        s = GameSession(GameConfig(horizon=6), seat, "broken")
        s.start()
        while not s.done:
            s.tick()
        assert [a for _, a in s.joint_actions] == [4] * 6
        summary = s.summary()["agent"]
        assert summary.get("errors", 0) + summary.get("planner_errors", 0) >= 1


def test_seats_are_chosen_by_what_the_agent_exposes():
    class Planning:
        name, obs_type = "planning", "lossless"

        def __init__(self):
            self.runtime = AgentRuntime(lambda obs: [2, 2])

        def act(self, obs):
            return self.runtime.act(obs)

    assert isinstance(make_seat(_Const(1)), DirectSeat)
    assert isinstance(make_seat(Planning()), RuntimeSeat)
    assert isinstance(make_seat(_Const(1), async_policy=True), RuntimeSeat)
    with pytest.raises(ValueError, match="asynchronous"):
        make_seat(AgentRuntime(lambda obs: [1], RuntimeConfig(synchronous=True)))


def test_async_policy_plays_its_action_one_tick_late():
    seat = make_seat(_Const(1), async_policy=True)
    s = GameSession(GameConfig(horizon=30), seat, "async")
    s.start()
    while not s.done:
        s.tick()
        time.sleep(0.005)   # the planner thread lands within a tick
    acts = [a for _, a in s.joint_actions]
    assert acts.count(1) >= 20 and set(acts) <= {1, 4}   # STAY only while a decision is in flight


# ----------------------------------------------------------------------------- protocol
@pytest.mark.parametrize("raw", ["not json", "[1, 2]", '"start"', '{"type": "jump"}', '{"action": 1}',
                                 '{"type": "action", "action": 6}', '{"type": "action", "action": -1}',
                                 '{"type": "action", "action": true}', '{"type": "action", "action": 1.0}',
                                 '{"type": "action", "action": "1"}', '{"type": "action"}'])
def test_malformed_messages_are_rejected(raw):
    with pytest.raises(ProtocolError):
        parse_message(raw)


def test_valid_messages_parse():
    assert parse_message('{"type": "action", "action": 5}') == ("action", 5)
    assert parse_message('{"type": "start"}') == ("start", None)
    assert parse_message('{"type": "quit", "extra": 1}') == ("quit", None)


def _app(config: ServerConfig = ServerConfig(game=FAST, partner="stub"), factory=None):
    return create_app(config, factory or (lambda agent, seed: _Const(4)))


async def _play(client: TestClient, keys=(2, 0, 5), start: bool = True) -> tuple[dict, list[dict]]:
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


def _run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


def test_a_game_over_the_websocket():
    async def body():
        async with TestClient(TestServer(_app())) as client:
            hello, msgs = await _play(client)
            assert hello["type"] == "hello" and hello["layout"]["width"] == 8 and hello["state"]["t"] == 0
            states = [m for m in msgs if m["type"] == "state"]
            assert [m["t"] for m in states] == list(range(1, 13))
            assert [m["time_left"] for m in states][-1] == 0
            end = msgs[-1]
            assert end["type"] == "end" and end["summary"]["ended"] == "finished"
            assert end["summary"]["steps"] == 12 and end["summary"]["slow_ticks"] == 0
            page = await client.get("/")
            assert page.status == 200 and "game.js" in await page.text()
            assert (await client.get("/static/game.js")).status == 200
    _run(body())


def test_malformed_websocket_messages_do_not_end_the_game():
    async def body():
        async with TestClient(TestServer(_app())) as client:
            ws = await client.ws_connect("/ws")
            await ws.receive_json(timeout=5)
            for raw in ("nope", "{}", '{"type": "action", "action": 99}'):
                await ws.send_str(raw)
                assert (await ws.receive_json(timeout=5))["type"] == "error"
            await ws.send_bytes(b"\x00\x01")
            assert "binary" in (await ws.receive_json(timeout=5))["message"]
            await ws.send_json({"type": "start"})
            kinds = [json.loads(m.data)["type"] async for m in ws]
            assert kinds.count("state") == 12 and kinds[-1] == "end"
            # A flood of bad messages closes that connection; an oversized one too; the server lives on.
            ws = await client.ws_connect("/ws")
            await ws.receive_json(timeout=5)
            for _ in range(MAX_BAD_MESSAGES + 5):
                await ws.send_str("bad")
            msgs = [m async for m in ws]
            assert ws.closed and ws.close_code == 1008 and len(msgs) <= MAX_BAD_MESSAGES
            ws = await client.ws_connect("/ws")
            await ws.receive_json(timeout=5)
            await ws.send_str("x" * 5000)
            _ = [m async for m in ws]
            assert ws.closed
            _, msgs = await _play(client)
            assert msgs[-1]["type"] == "end"
    _run(body())


def test_closing_the_connection_ends_the_game():
    config = ServerConfig(game=GameConfig(horizon=400, fps=30.0), partner="slow")
    rts = []

    def factory(agent, seed):
        rts.append(slow_runtime(0.05))
        return rts[-1]

    async def body():
        async with TestClient(TestServer(_app(config, factory))) as client:
            ws = await client.ws_connect("/ws")
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "start"})
            for _ in range(5):
                assert (await ws.receive_json(timeout=5))["type"] == "state"
            await ws.close()
            for _ in range(100):
                info = await (await client.get("/api/games")).json()
                if not info["running"] and info["finished"]:
                    break
                await asyncio.sleep(0.02)
            assert info["running"] == [] and info["finished"][0]["ended"] == "closed"
            assert 5 <= info["finished"][0]["steps"] < 400
    _run(body())
    for _ in range(100):   # the runtime is closed in the background, without blocking the loop
        if rts[0]._closed and not rts[0].planning:
            break
        time.sleep(0.02)
    assert rts[0]._closed and not rts[0].planning


def test_quit_ends_the_game_and_it_is_not_recorded(tmp_path):
    config = ServerConfig(game=GameConfig(horizon=400, fps=30.0), partner="stub", record_dir=str(tmp_path))

    async def body():
        async with TestClient(TestServer(_app(config))) as client:
            ws = await client.ws_connect("/ws")
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "start"})
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "quit"})
            msgs = [json.loads(m.data) async for m in ws]
            assert msgs[-1]["type"] == "end" and msgs[-1]["summary"]["ended"] == "quit"
            assert "recorded" not in msgs[-1]["summary"]
    _run(body())
    assert not list(tmp_path.iterdir())


def test_two_games_at_once_and_a_third_is_refused_when_full():
    config = ServerConfig(game=GameConfig(horizon=30, fps=30.0), partner="slow", max_games=2)

    async def body():
        async with TestClient(TestServer(_app(config, lambda agent, seed: slow_runtime(0.05)))) as client:
            a, b = await client.ws_connect("/ws"), await client.ws_connect("/ws")
            hellos = [await ws.receive_json(timeout=5) for ws in (a, b)]
            assert {h["game"] for h in hellos} == {1, 2}
            refused = await client.ws_connect("/ws")
            refusal = await refused.receive_json(timeout=5)
            assert refusal["type"] == "error" and refusal["fatal"] and "2 games" in refusal["message"]
            for ws in (a, b):
                await ws.send_json({"type": "start"})
            for ws in (a, b):
                assert (await ws.receive_json(timeout=5))["type"] == "state"
            info = await (await client.get("/api/games")).json()
            assert len(info["running"]) == 2 and all(g["ticking"] for g in info["running"])
            for ws, key in ((a, 1), (b, 3)):
                await ws.send_json({"type": "action", "action": key})
            ends = []
            for ws in (a, b):  # an async comprehension nested in a plain one needs Python 3.11
                ends.append([json.loads(m.data) async for m in ws][-1])
            assert [e["summary"]["ended"] for e in ends] == ["finished", "finished"]
            assert [e["summary"]["keys_received"] for e in ends] == [1, 1]
            assert (await (await client.get("/api/games")).json())["running"] == []
    _run(body())


def test_cross_origin_pages_are_refused():
    async def body():
        async with TestClient(TestServer(_app())) as client:
            r = await client.get("/ws", headers={"Origin": "http://evil.example", "Connection": "Upgrade",
                                                 "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
                                                 "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="})
            assert r.status == 403
    _run(body())


def test_a_partner_that_fails_to_load_is_reported_to_the_page():
    def factory(agent, seed):
        raise FileNotFoundError("no weights")

    async def body():
        async with TestClient(TestServer(_app(factory=factory))) as client:
            ws = await client.ws_connect("/ws")
            msg = await ws.receive_json(timeout=5)
            assert msg["type"] == "error" and msg["fatal"] and "no weights" in msg["message"]
            assert (await (await client.get("/api/games")).json())["running"] == []
    _run(body())


# ----------------------------------------------------------------------------- recording
def _played(steps: int = 120) -> GameSession:
    """A real partner (scripted, potting onions) with a stub human, long enough to cook."""
    s = GameSession(GameConfig(horizon=steps), make_seat(partners.load_partner(
        "scripted_onion_first", "counter_circuit", "player_1", 0)), "scripted_onion_first")
    s.start()
    human, rng = Scripted(), np.random.default_rng(0)
    while not s.done:
        s.press(int(rng.integers(6)) if rng.random() < 0.5 else human.next())
        s.tick()
    return s


def test_recording_round_trips_through_human_data(tmp_path):
    s = _played()
    assert any(o["name"] == "soup" for st in s.states for o in st["objects"])   # pots were used
    game = make_game("counter_circuit", s.states, s.joint_actions, s.soups, "live/counter_circuit/x/human-player_0/t")
    path = save_game(game, tmp_path, {"partner": s.partner})
    (back,) = read_games(path)
    assert back.num_steps == s.timestep and back.split == "live"
    assert np.array_equal(back.joint_actions, np.array(s.joint_actions))
    assert int(back.soups_delivered.sum()) == sum(s.soups)
    lay = load_layout("counter_circuit")
    for a, b in zip(back.states, s.states):   # every recorded state reads back as the same kitchen
        ea, eb = from_state_dict(lay, a), from_state_dict(lay, b)
        assert all(np.array_equal(getattr(ea, k), getattr(eb, k)) for k in vars(ea))
    report = replay(back)
    assert report.num_steps == s.timestep and report.mismatches == ()
    meta = json.loads(path.with_name(path.name.replace(".json.gz", ".meta.json")).read_text())
    assert meta["partner"] == s.partner and meta["num_steps"] == s.timestep
    assert [g.game_id for g in load_recorded(tmp_path)] == [game.game_id]


def test_the_server_records_finished_games_only(tmp_path):
    config = ServerConfig(game=FAST, partner="stub", record_dir=str(tmp_path))

    async def body():
        async with TestClient(TestServer(_app(config))) as client:
            _, msgs = await _play(client)
            assert msgs[-1]["summary"]["recorded"].endswith(".json.gz")
            ws = await client.ws_connect("/ws")   # a game closed before its end is not saved
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "start"})
            await ws.receive_json(timeout=5)
            await ws.close()
            await asyncio.sleep(0.2)
    _run(body())
    (game,) = load_recorded(tmp_path)
    assert game.num_steps == FAST.horizon and replay(game).mismatches == ()


def test_mixed_soups_cannot_be_recorded():
    state = {"players": [{"position": (1, 1), "orientation": (0, 1), "held_object": None},
                         {"position": (3, 1), "orientation": (0, 1), "held_object": None}],
             "objects": [{"name": "soup", "position": (2, 0), "cooking_tick": -1,
                          "_ingredients": [{"name": "onion", "position": (2, 0)},
                                           {"name": "tomato", "position": (2, 0)}]}], "timestep": 3}
    with pytest.raises(RecordingError, match="mixed soup"):
        compact_state(state)


# ----------------------------------------------------------------------------- partners and CLI
def test_unshipped_dizco_is_an_error_listing_the_partners(capsys, monkeypatch, tmp_path):
    import dizco_agent.policy
    monkeypatch.setattr(dizco_agent.policy, "CHECKPOINTS", tmp_path)   # a checkout without DiZCo's models
    assert not partners._dizco_shipped("counter_circuit")
    assert "dizco" not in partners.available_partners("counter_circuit")
    with pytest.raises(partners.PartnerUnavailable, match="human_proxy"):
        partners.load_partner("dizco", "counter_circuit", "player_1")
    assert cli.main(["--partner", "dizco"]) == 2
    err = capsys.readouterr().err
    assert "'dizco' is not available" in err and "scripted_onion_first" in err
    assert cli.main(["--partner", "no_such_policy"]) == 2


def test_dizco_is_loaded_as_a_planning_agent_behind_the_queue(monkeypatch):
    """With DizcoPolicy's models in place, ``dizco`` is that policy, seated behind its runtime."""
    class FakeDizco:
        name, obs_type = "dizco", "lossless"

        def __init__(self, agent):
            self.agent, self.seeded = agent, None
            self.runtime = AgentRuntime(lambda ctx: [2, 2, 2])

        @classmethod
        def from_pretrained(cls, layout, agent="player_0"):
            return cls(agent)

        def seed(self, seed):
            self.seeded = seed

        def act(self, obs):
            return self.runtime.act(obs)

    monkeypatch.setattr(partners, "_dizco_class", lambda: FakeDizco)
    monkeypatch.setattr(partners, "_dizco_shipped", lambda layout: True)
    policy = partners.load_partner("dizco", "counter_circuit", "player_1", seed=7)
    assert policy.agent == "player_1" and policy.seeded == 7
    assert isinstance(make_seat(policy), RuntimeSeat)
    assert partners.available_partners("counter_circuit")[0] == "dizco"


def test_cli_builds_the_server_from_its_flags(monkeypatch):
    served = {}

    async def fake_serve(app, host, port):
        served.update(host=host, port=port, app=app)

    monkeypatch.setattr(cli, "_serve", fake_serve)
    assert cli.main(["--partner", "scripted_lazy", "--fps", "10", "--horizon", "50", "--human-seat", "player_1"]) == 0
    assert served["host"] == "127.0.0.1" and served["port"] == 0
    cfg = served["app"][STATE].config
    assert (cfg.game.fps, cfg.game.horizon, cfg.game.human_seat, cfg.partner) == (10, 50, "player_1", "scripted_lazy")


def test_cli_prints_the_address_and_serves_the_page():
    proc = subprocess.Popen([sys.executable, "-m", "dizco_agent.live", "--partner", "scripted_lazy"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline()
        url = re.search(r"http://127\.0\.0\.1:\d+/", line)
        assert url, line
        with urllib.request.urlopen(url.group(0), timeout=10) as r:
            assert r.status == 200 and b"<canvas" in r.read()
    finally:
        proc.terminate()
        proc.wait(10)
