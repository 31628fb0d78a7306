"""The live-play web server: one page, one websocket per game, one fixed-rate tick task per game.

aiohttp serves ``static/`` and ``/ws``. A connection gets its own ``GameSession`` (and a fresh
partner policy); the game starts when the page sends ``{"type": "start"}``. From then an asyncio
task ticks at ``fps``: the person's latest key since the last tick (else STAY), the agent's
immediate action, one env step, and the new state to the page. Nothing in a tick awaits the agent
or the page: frames go through a small latest-wins outbox, so a slow page drops frames instead of
stalling the game, and planning agents run behind ``AgentRuntime`` (see ``session``).

Messages from the page: ``{"type": "start"}``, ``{"type": "action", "action": 0..5}``,
``{"type": "quit"}``. Anything else is answered with ``{"type": "error"}`` and otherwise ignored;
after ``MAX_BAD_MESSAGES`` the connection is closed. A closed connection ends its game.
To the page: ``hello`` (kitchen, seats, clock, first state), ``state`` each tick, ``end``
(the summary), ``error``.
"""
from __future__ import annotations

import asyncio
import dataclasses
import itertools
import json
import logging
import threading
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable
from urllib.parse import urlparse

from aiohttp import WSMsgType, web

from dizco_envs.overcooked.constants import NUM_ACTIONS

from .recording import RecordingError, make_game, new_game_id, save_game
from .session import GameConfig, GameSession, make_seat

log = logging.getLogger("dizco.live")
STATIC = Path(__file__).resolve().parent / "static"
MAX_MESSAGE_BYTES = 1024       # the page's messages are a few dozen bytes
MAX_BAD_MESSAGES = 20          # malformed messages tolerated per connection before it is closed
FRAMES_KEPT = 3                # state frames queued for a slow page before the oldest is dropped

PartnerFactory = Callable[[str, int], Any]   # (agent seat, seed) -> policy or AgentRuntime


@dataclass(frozen=True)
class ServerConfig:
    game: GameConfig = GameConfig()
    partner: str = "dizco"
    record_dir: str | None = None   # save each finished game here (human_data per-step format)
    max_games: int = 4              # games at once; each ticks on the one event loop
    async_partner: bool = False     # put an ordinary policy behind an AgentRuntime too


class ProtocolError(ValueError):
    """A message from the page that is not part of the protocol."""


def parse_message(raw: str) -> tuple[str, int | None]:
    """(kind, action) of one page message; raises ProtocolError saying what is wrong."""
    try:
        msg = json.loads(raw)
    except ValueError:
        raise ProtocolError("message is not JSON") from None
    if not isinstance(msg, dict):
        raise ProtocolError("message must be a JSON object")
    kind = msg.get("type")
    if kind == "action":
        a = msg.get("action")
        if type(a) is not int or not 0 <= a < NUM_ACTIONS:
            raise ProtocolError(f"'action' must be an integer in 0..{NUM_ACTIONS - 1}, got {a!r}")
        return kind, a
    if kind in ("start", "quit"):
        return kind, None
    raise ProtocolError(f"unknown message type {kind!r}; expected start, action or quit")


class Outbox:
    """Messages to one page. State frames are droppable (each is a full state); the rest are not.

    The sender task drains it; after the ``final`` message it closes the websocket.
    """

    def __init__(self) -> None:
        self._q: deque[tuple[str, bool, bool]] = deque()
        self._ready = asyncio.Event()
        self.dropped = 0

    def put(self, msg: dict, droppable: bool = False, final: bool = False) -> None:
        if droppable:
            while sum(d for _, d, _ in self._q) >= FRAMES_KEPT:
                oldest = next(i for i, (_, d, _) in enumerate(self._q) if d)
                del self._q[oldest]
                self.dropped += 1
        self._q.append((json.dumps(msg, separators=(",", ":")), droppable, final))
        self._ready.set()

    async def run(self, ws: web.WebSocketResponse) -> None:
        try:
            while True:
                await self._ready.wait()
                self._ready.clear()
                while self._q:
                    text, _, final = self._q.popleft()
                    await ws.send_str(text)
                    if final:
                        await ws.close()
                        return
        except (ConnectionError, RuntimeError):   # the page went away: nothing left to tell it
            return


@dataclass(eq=False)
class LiveGame:
    number: int
    session: GameSession
    outbox: Outbox
    ticker: asyncio.Task | None = None
    finisher: asyncio.Task | None = None
    late_ms: list[float] = field(default_factory=list)
    summary: dict | None = None


class LiveState:
    """What the app shares across connections: config, partner factory, games, finished summaries."""

    def __init__(self, config: ServerConfig, factory: PartnerFactory):
        self.config, self.factory = config, factory
        self.games: dict[int, LiveGame] = {}
        self.loading = 0   # connections whose partner is being built: they hold a slot too
        self.summaries: deque[dict] = deque(maxlen=100)
        self.numbers = itertools.count(1)
        self.sockets: set[web.WebSocketResponse] = set()
        self.tasks: set[asyncio.Task] = set()   # tick and clean-up tasks, awaited at shutdown


STATE = web.AppKey("live_state", LiveState)


def _origin_ok(request: web.Request) -> bool:
    """Pages of other sites must not drive a local game; clients without an Origin are not browsers."""
    origin = request.headers.get("Origin")
    return origin is None or urlparse(origin).netloc == request.host


async def _run_ticks(live: LiveState, game: LiveGame) -> None:
    """Tick at a fixed rate until the game ends; a stall is not caught up with a burst of ticks."""
    s, loop = game.session, asyncio.get_running_loop()
    period = 1.0 / s.config.fps
    deadline = loop.time()
    while not s.done:
        deadline += period
        delay = deadline - loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
        late = loop.time() - deadline
        if late > period:
            deadline = loop.time()
        if s.done:   # the page closed while we slept
            break
        try:
            frame = s.tick()
        except Exception:
            log.exception("game %d: a tick failed; ending the game", game.number)
            s.end("error")
            break
        game.late_ms.append(late * 1000)
        game.outbox.put(frame, droppable=True)
    await _finish(live, game)


def _finish(live: LiveState, game: LiveGame) -> asyncio.Future:
    """End ``game`` once (summary, recording, release the agent); every caller awaits the same task."""
    if game.finisher is None:
        game.finisher = _spawn(live, _finish_once(live, game))
    return asyncio.shield(game.finisher)


async def _finish_once(live: LiveState, game: LiveGame) -> None:
    s = game.session
    summary = s.summary()
    late = game.late_ms or [0.0]
    summary.update(game=game.number, tick_late_max_ms=round(max(late), 3),
                   tick_late_mean_ms=round(sum(late) / len(late), 3), frames_dropped=game.outbox.dropped)
    record_dir = live.config.record_dir
    if record_dir and s.ended == "finished":
        try:
            path = await asyncio.to_thread(_record, s, record_dir, dict(summary))
            summary["recorded"] = path.name
        except (RecordingError, OSError) as e:
            summary["record_error"] = str(e)
            log.error("game %d was not recorded: %s", game.number, e)
    # Closing a runtime joins its planner thread, which may be mid-plan: never wait for it here.
    threading.Thread(target=s.seat.close, name=f"close-game-{game.number}", daemon=True).start()
    game.summary = summary
    live.summaries.append(summary)
    live.games.pop(game.number, None)   # a finished game holds no slot, even while its socket closes
    agent = summary["agent"]
    p95 = agent.get("latency_p95_ms")
    log.info("game %d %s: score %d, soups %d, steps %d, slow ticks %d, underruns %s, planner p95 %s ms",
             game.number, s.ended, summary["score"], summary["soups"], summary["steps"], summary["slow_ticks"],
             agent.get("underruns", "-"), "-" if p95 is None else f"{p95:.1f}")
    game.outbox.put({"type": "end", "summary": summary}, final=True)


def _record(s: GameSession, record_dir: str, summary: dict) -> Path:
    game_id = new_game_id(s.config.layout, s.partner, s.human)
    game = make_game(s.config.layout, s.states, s.joint_actions, s.soups, game_id)
    meta = {"partner": s.partner, "human_seat": s.human, "fps": s.config.fps, "horizon": s.config.horizon,
            "summary": summary}
    return save_game(game, record_dir, meta)


async def _refuse(ws: web.WebSocketResponse, message: str) -> web.WebSocketResponse:
    await ws.send_json({"type": "error", "fatal": True, "message": message})
    await ws.close()
    return ws


async def websocket(request: web.Request) -> web.WebSocketResponse:
    live = request.app[STATE]
    if not _origin_ok(request):
        raise web.HTTPForbidden(text="cross-origin websocket refused")
    ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_MESSAGE_BYTES)
    await ws.prepare(request)
    if len(live.games) + live.loading >= live.config.max_games:
        return await _refuse(ws, f"the server is running {live.config.max_games} games already; try again later")
    number = next(live.numbers)
    cfg = dataclasses.replace(live.config.game, seed=live.config.game.seed + number - 1)
    live.loading += 1
    agent_seat = "player_1" if cfg.human_seat == "player_0" else "player_0"

    def build() -> tuple[GameSession, dict]:   # loading and the first reset are slow: off the loop
        seat = make_seat(live.factory(agent_seat, cfg.seed), live.config.async_partner)
        session = GameSession(cfg, seat, live.config.partner)
        return session, session.start()
    try:
        session, first = await asyncio.to_thread(build)
    except Exception as e:
        log.exception("game %d: the partner could not be set up", number)
        return await _refuse(ws, f"the partner {live.config.partner!r} could not be set up: {e}")
    finally:
        live.loading -= 1
    game = LiveGame(number, session, Outbox())
    live.games[number] = game
    live.sockets.add(ws)
    sender = asyncio.create_task(game.outbox.run(ws))
    game.outbox.put({**session.hello(), "game": number, "state": first})
    bad = 0
    try:
        async for msg in ws:
            if msg.type != WSMsgType.TEXT:
                if msg.type == WSMsgType.BINARY:
                    bad += 1
                    game.outbox.put({"type": "error", "message": "binary messages are not accepted"})
                    continue
                break
            try:
                kind, action = parse_message(msg.data)
            except ProtocolError as e:
                bad += 1
                game.outbox.put({"type": "error", "message": str(e)})
                if bad >= MAX_BAD_MESSAGES:
                    await ws.close(code=1008, message=b"too many malformed messages")
                    break
                continue
            if kind == "start" and game.ticker is None:
                game.ticker = _spawn(live, _run_ticks(live, game))
            elif kind == "action" and game.ticker is not None and not session.done:
                session.press(action)
            elif kind == "quit":
                session.end("quit")
                if game.ticker is None:
                    await _finish(live, game)
    finally:
        # aiohttp may cancel this handler when the page goes away; the cleanup runs as its own task
        # so that cancellation neither skips it nor reaches the tick task (awaiting a task directly
        # would cancel it too).
        session.end("closed")   # no-op when the game had already ended
        await asyncio.shield(_spawn(live, _after_connection(live, game, ws, sender)))
    return ws


async def _after_connection(live: LiveState, game: LiveGame, ws: web.WebSocketResponse,
                            sender: asyncio.Task) -> None:
    if game.ticker is not None:
        await asyncio.wait([game.ticker])   # it notices the end within one tick, then finishes the game
    await _finish(live, game)
    await asyncio.wait([sender], timeout=2.0)
    sender.cancel()
    live.sockets.discard(ws)
    live.games.pop(game.number, None)


def _spawn(live: LiveState, coro) -> asyncio.Task:
    """A task the app keeps a reference to (the loop only holds weak ones) until it is done."""
    task = asyncio.ensure_future(coro)
    live.tasks.add(task)
    task.add_done_callback(live.tasks.discard)
    return task


async def index(request: web.Request) -> web.FileResponse:
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})


async def games(request: web.Request) -> web.Response:
    """Running games and the latest summaries (for tests and whoever runs a study)."""
    live = request.app[STATE]
    running = [{"game": g.number, "steps": g.session.timestep, "ticking": g.ticker is not None}
               for g in list(live.games.values())]
    return web.json_response({"running": running, "finished": list(live.summaries)})


async def _shutdown(app: web.Application) -> None:
    """End every game (so each is summarised) and close its page before the loop stops."""
    live = app[STATE]
    for game in list(live.games.values()):
        game.session.end("closed")
    for ws in list(live.sockets):
        await ws.close(code=1001, message=b"server shutting down")
    if live.tasks:
        await asyncio.wait(list(live.tasks), timeout=3.0)


def create_app(config: ServerConfig, factory: PartnerFactory | None = None) -> web.Application:
    """The web app; ``factory(agent_seat, seed)`` builds each game's partner (default: by name)."""
    if factory is None:
        from .partners import load_partner
        layout = config.game.layout
        factory = lambda agent, seed: load_partner(config.partner, layout, agent, seed)  # noqa: E731
    app = web.Application()
    app[STATE] = LiveState(config, factory)
    app.router.add_get("/", index)
    app.router.add_get("/ws", websocket)
    app.router.add_get("/api/games", games)
    app.router.add_static("/static/", STATIC)
    app.on_shutdown.append(_shutdown)
    return app


class BackgroundServer:
    """The app served on its own event loop in a daemon thread: for tests and notebooks.

    >>> with BackgroundServer(create_app(ServerConfig(...), factory)) as srv:   # doctest: +SKIP
    ...     print(srv.url)
    """

    def __init__(self, app: web.Application, host: str = "127.0.0.1", port: int = 0):
        self.app, self.host, self.port = app, host, port
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name="dizco-live", daemon=True)
        self._runner: web.AppRunner | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    async def _start(self) -> None:
        self._runner = web.AppRunner(self.app, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = int(self._runner.addresses[0][1])

    def __enter__(self) -> "BackgroundServer":
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._start(), self.loop).result(10)
        return self

    def __exit__(self, *exc) -> None:
        if self._runner is not None:
            asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5)
        self.loop.close()

    def state(self) -> LiveState:
        return self.app[STATE]
