"""End to end: real headless Chromium plays a short live game with key presses against a slow planner.

Needs Debian's ``chromium`` and ``chromium-driver`` (and the ``selenium`` package); without them
the test is skipped, saying what to install. The browser only talks to the test's own server on
127.0.0.1, with background networking off.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import threading
import time
from pathlib import Path

import pytest

from dizco_agent.live.server import BackgroundServer, ServerConfig, create_app
from dizco_agent.live.session import GameConfig
from dizco_agent.runtime import AgentRuntime
from dizco_agent.runtime_config import RuntimeConfig

CHROMIUM = os.environ.get("DIZCO_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("DIZCO_CHROMEDRIVER", "/usr/bin/chromedriver")
HORIZON, FPS = 45, 15.0
PLANNER_S = 0.25   # each plan takes ~4 ticks: a tick that waited for it would be obvious
BUDGET_MS = 100    # an agent call over this is a tick that waited (a wait here lasts ~PLANNER_S)

if not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
    pytest.skip(f"headless Chromium is not installed ({CHROMIUM}, {CHROMEDRIVER}); "
                "install it with: apt-get install -y chromium chromium-driver", allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver", reason="pip install selenium")
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

SOUP = {"name": "soup", "position": (6, 2), "_ingredients": [{"name": "onion", "position": (6, 2)}] * 3,
        "cooking_tick": 20}
# The person stands at the serving window with a ready soup, so one space press scores; a pot is
# cooking and another has an onion in it, so the picture shows every kind of pot.
START = {"players": [{"position": (6, 2), "orientation": (1, 0), "held_object": SOUP},
                     {"position": (3, 1), "orientation": (0, 1),
                      "held_object": {"name": "onion", "position": (3, 1)}}],
         "objects": [{"name": "soup", "position": (3, 0), "cooking_tick": 4,
                      "_ingredients": [{"name": "onion", "position": (3, 0)}] * 3},
                     {"name": "soup", "position": (4, 0), "cooking_tick": -1,
                      "_ingredients": [{"name": "onion", "position": (4, 0)}]},
                     {"name": "dish", "position": (0, 1)}, {"name": "onion", "position": (2, 2)}],
         "timestep": 0}


def slow_agent(agent: str, seed: int) -> AgentRuntime:
    """A planning agent whose planner takes PLANNER_S per plan (west, west, east, east, ...)."""
    def plan(obs):
        time.sleep(PLANNER_S)
        return [3, 3, 2, 2, 3, 3, 2, 2]
    return AgentRuntime(plan, RuntimeConfig(queue_size=8, replan_threshold=3))


@pytest.fixture()
def browser():
    profile = tempfile.mkdtemp(prefix="dizco-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1000,760", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=CHROMEDRIVER))
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def js(driver, expr: str):
    return driver.execute_script(f"return {expr};")


def test_a_person_plays_a_game_in_chromium(browser, tmp_path):
    t_start = time.perf_counter()
    game = GameConfig(horizon=HORIZON, fps=FPS, start_state=START, agent_budget_ms=BUDGET_MS)
    config = ServerConfig(game=game, partner="slow planner",
                          record_dir=str(tmp_path))
    with BackgroundServer(create_app(config, slow_agent)) as srv:
        browser.get(srv.url)
        wait = WebDriverWait(browser, 15, poll_frequency=0.02)
        wait.until(lambda d: js(d, "window.dizco && window.dizco.status") == "ready")
        clock = browser.find_element("id", "time")
        steps_before = int(clock.get_attribute("data-steps"))
        body = browser.find_element("tag name", "body")
        start_pos = js(browser, "window.dizco.frame.players[0].pos")
        assert start_pos == [6, 2]

        body.send_keys(Keys.SPACE)   # starts the game
        wait.until(lambda d: js(d, "window.dizco.status") == "playing")
        body.send_keys(Keys.SPACE)   # serves the soup in hand
        wait.until(lambda d: js(d, "window.dizco.frame.score") > 0)
        body.send_keys(Keys.ARROW_UP)
        wait.until(lambda d: js(d, "window.dizco.frame.players[0].pos") != start_pos)
        assert js(browser, "window.dizco.frame.players[0].pos") == [6, 1]
        wait.until(lambda d: len(js(d, "window.dizco.frame.plan")) > 0)   # the agent's plan is drawn
        shot = Path(os.environ.get("DIZCO_LIVE_SCREENSHOT", tmp_path / "live_midgame.png"))
        browser.save_screenshot(str(shot))
        assert browser.find_element("id", "score").text == "20"
        assert browser.find_element("id", "soups").text == "1"
        assert int(clock.get_attribute("data-steps")) < steps_before

        WebDriverWait(browser, HORIZON / FPS + 10, poll_frequency=0.05).until(
            lambda d: js(d, "window.dizco.status") == "ended")
        summary = js(browser, "window.dizco.summary")
        frames = js(browser, "window.dizco.frames")
        assert "Time's up" in browser.find_element("id", "message").text
        assert "underruns" in browser.find_element("id", "summary").text
        assert clock.text == "0:00" and clock.get_attribute("data-steps") == "0"
    assert summary["ended"] == "finished" and summary["steps"] == HORIZON
    assert summary["score"] == 20 and summary["soups"] == 1
    assert summary["keys_received"] >= 2
    # No tick waited on the planner: every agent call returned at once, although each plan took
    # PLANNER_S, and the queue ran dry while plans were in flight (underruns) instead of stalling.
    assert summary["slow_ticks"] == 0 and summary["agent_call_max_ms"] < BUDGET_MS
    assert summary["agent"]["plans"] >= 2 and summary["agent"]["underruns"] >= 1
    assert summary["agent"]["latency_median_ms"] >= PLANNER_S * 1000 * 0.9
    assert summary["tick_late_max_ms"] < 500   # the clock kept its rate (loose: CI machines are busy)
    assert frames + summary["frames_dropped"] >= HORIZON
    assert summary["recorded"] and (tmp_path / summary["recorded"]).exists()
    assert time.perf_counter() - t_start < 60
    assert not [t for t in threading.enumerate() if t.name == "dizco-live"]
