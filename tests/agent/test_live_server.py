"""Live play, the server: the message protocol, games over the websocket, partners and the CLI."""
from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import time
import urllib.request

import pytest
from aiohttp.test_utils import TestClient, TestServer

from dizco_agent.live import cli, partners
from dizco_agent.live.server import MAX_BAD_MESSAGES, STATE, ProtocolError, ServerConfig, parse_message
from dizco_agent.live.session import GameConfig, RuntimeSeat, make_seat
from dizco_agent.runtime import AgentRuntime
from tests.agent.live_stubs import app, play, run, slow_runtime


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



def test_a_game_over_the_websocket():
    async def body():
        async with TestClient(TestServer(app())) as client:
            hello, msgs = await play(client)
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
    run(body())


def test_malformed_websocket_messages_do_not_end_the_game():
    async def body():
        async with TestClient(TestServer(app())) as client:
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
            _, msgs = await play(client)
            assert msgs[-1]["type"] == "end"
    run(body())


def test_closing_the_connection_ends_the_game():
    config = ServerConfig(game=GameConfig(horizon=400, fps=30.0), partner="slow")
    rts = []

    def factory(agent, seed):
        rts.append(slow_runtime(0.05))
        return rts[-1]

    async def body():
        async with TestClient(TestServer(app(config, factory))) as client:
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
    run(body())
    for _ in range(100):   # the runtime is closed in the background, without blocking the loop
        if rts[0]._closed and not rts[0].planning:
            break
        time.sleep(0.02)
    assert rts[0]._closed and not rts[0].planning


def test_quit_ends_the_game_and_it_is_not_recorded(tmp_path):
    config = ServerConfig(game=GameConfig(horizon=400, fps=30.0), partner="stub", record_dir=str(tmp_path))

    async def body():
        async with TestClient(TestServer(app(config))) as client:
            ws = await client.ws_connect("/ws")
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "start"})
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "quit"})
            msgs = [json.loads(m.data) async for m in ws]
            assert msgs[-1]["type"] == "end" and msgs[-1]["summary"]["ended"] == "quit"
            assert "recorded" not in msgs[-1]["summary"]
    run(body())
    assert not list(tmp_path.iterdir())


def test_two_games_at_once_and_a_third_is_refused_when_full():
    config = ServerConfig(game=GameConfig(horizon=30, fps=30.0), partner="slow", max_games=2)

    async def body():
        async with TestClient(TestServer(app(config, lambda agent, seed: slow_runtime(0.05)))) as client:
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
    run(body())


def test_cross_origin_pages_are_refused():
    async def body():
        async with TestClient(TestServer(app())) as client:
            r = await client.get("/ws", headers={"Origin": "http://evil.example", "Connection": "Upgrade",
                                                 "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
                                                 "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="})
            assert r.status == 403
    run(body())


def test_a_partner_that_fails_to_load_is_reported_to_the_page():
    def factory(agent, seed):
        raise FileNotFoundError("no weights")

    async def body():
        async with TestClient(TestServer(app(factory=factory))) as client:
            ws = await client.ws_connect("/ws")
            msg = await ws.receive_json(timeout=5)
            assert msg["type"] == "error" and msg["fatal"] and "no weights" in msg["message"]
            assert (await (await client.get("/api/games")).json())["running"] == []
    run(body())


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
        def from_pretrained(cls, layout, agent="player_0", **overrides):
            made = cls(agent)
            made.overrides = overrides
            return made

        def seed(self, seed):
            self.seeded = seed

        def act(self, obs):
            return self.runtime.act(obs)

    monkeypatch.setattr(partners, "_dizco_class", lambda: FakeDizco)
    monkeypatch.setattr(partners, "_dizco_shipped", lambda layout: True)
    policy = partners.load_partner("dizco", "counter_circuit", "player_1", seed=7)
    assert policy.agent == "player_1" and policy.seeded == 7 and policy.overrides == {}
    assert isinstance(make_seat(policy), RuntimeSeat)
    assert partners.available_partners("counter_circuit")[0] == "dizco"
    # the command line's planner settings reach every game's DiZCo, the first and the fresh ones
    served = {}

    async def fake_serve(app, host, port):
        served["app"] = app

    monkeypatch.setattr(cli, "_serve", fake_serve)
    assert cli.main(["--partner", "dizco", "--world-sampler-steps", "4", "--proposer-guidance", "1.5"]) == 0
    factory = served["app"][STATE].factory
    for _ in range(2):
        assert factory("player_1", 3).overrides == {"async_world_sampler_steps": 4, "async_proposer_guidance": 1.5}


def test_planner_settings_are_refused_for_other_partners(capsys):
    with pytest.raises(ValueError, match=r"planner settings \['world_sampler_steps'\] apply to 'dizco' only"):
        partners.load_partner("scripted_lazy", "counter_circuit", "player_1", dizco_settings={"world_sampler_steps": 1})
    assert cli.main(["--partner", "scripted_lazy", "--proposer-guidance", "1"]) == 2
    assert "apply to 'dizco' only, not to 'scripted_lazy'" in capsys.readouterr().err


def test_cli_builds_the_server_from_its_flags(monkeypatch):
    served = {}

    async def fake_serve(app, host, port):
        served.update(host=host, port=port, app=app)

    monkeypatch.setattr(cli, "_serve", fake_serve)
    assert cli.main(["--partner", "scripted_lazy", "--fps", "10", "--horizon", "50", "--human-seat", "player_1"]) == 0
    assert served["host"] == "127.0.0.1" and served["port"] == 0
    cfg = served["app"][STATE].config
    assert (cfg.game.fps, cfg.game.horizon, cfg.game.human_seat, cfg.partner) == (10, 50, "player_1", "scripted_lazy")


def test_cli_plays_on_one_torch_thread_unless_told(monkeypatch, capsys):
    import torch
    monkeypatch.setattr(cli, "_serve", lambda app, host, port: asyncio.sleep(0))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert cli.main(["--partner", "scripted_lazy"]) == 0 and torch.get_num_threads() == 1
        assert cli.main(["--partner", "scripted_lazy", "--threads", "2"]) == 0 and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert cli.main(["--partner", "scripted_lazy", "--threads", "0"]) == 2
    assert "--threads must be >= 1, got 0" in capsys.readouterr().err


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
