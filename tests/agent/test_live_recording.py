"""Live play, recording: finished games are saved in the human-data format and replay exactly."""
from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
from aiohttp.test_utils import TestClient, TestServer

from dizco_agent.live import partners
from dizco_agent.live.recording import RecordingError, compact_state, load_recorded, make_game, save_game
from dizco_agent.live.server import ServerConfig
from dizco_agent.live.session import GameConfig, GameSession, make_seat
from dizco_envs.human_data import read_games, replay
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.state_dict import from_state_dict
from tests.agent.live_stubs import FAST, Scripted, app, play, run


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
        async with TestClient(TestServer(app(config))) as client:
            _, msgs = await play(client)
            assert msgs[-1]["summary"]["recorded"].endswith(".json.gz")
            ws = await client.ws_connect("/ws")   # a game closed before its end is not saved
            await ws.receive_json(timeout=5)
            await ws.send_json({"type": "start"})
            await ws.receive_json(timeout=5)
            await ws.close()
            await asyncio.sleep(0.2)
    run(body())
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
