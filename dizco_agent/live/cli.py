"""``dizco play``: serve a live Overcooked game against an agent to a browser on this machine.

    dizco play --layout counter_circuit --partner dizco
    dizco play --partner human_proxy --record games/ --fps 6.7 --horizon 400
    dizco play --partner dizco --world-sampler-steps 4 --proposer-guidance 1.5   # the offline sampler

Open the printed address; arrow keys (or WASD) move, space interacts, a tick without a key is
STAY. The partner is loaded before the server starts, so a name that cannot be played fails here
with the list of partners that can.
"""
from __future__ import annotations

import argparse
import asyncio
import ipaddress
import logging
import sys
from typing import Any

from .partners import PartnerUnavailable, available_partners, load_partner
from .server import ServerConfig, create_app
from .session import GameConfig


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dizco play", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layout", default="counter_circuit")
    p.add_argument("--partner", default="dizco", help="dizco or any shipped policy (see --list-partners)")
    p.add_argument("--list-partners", action="store_true", help="print the partners of --layout and exit")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default: this machine only)")
    p.add_argument("--port", type=int, default=0, help="0 picks a free port")
    p.add_argument("--fps", type=float, default=6.7, help="ticks per second (the 2019 studies: ~6.7)")
    p.add_argument("--horizon", type=int, default=400, help="steps per game")
    p.add_argument("--record", metavar="DIR", help="save each finished game here (human-data format)")
    p.add_argument("--human-seat", choices=("player_0", "player_1"), default="player_0")
    p.add_argument("--max-games", type=int, default=4, help="games at once")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--agent-budget-ms", type=float, default=20.0,
                   help="an agent call longer than this is counted as a slow tick")
    p.add_argument("--async-partner", action="store_true",
                   help="run an ordinary policy behind the asynchronous action queue too")
    # One thread: the agent's planner shares the CPU with its partner-inference thread and the
    # game loop, and torch's default (a thread per core) slowed the real-time agent's plans from
    # ~260-280 to ~400-475 ms median on 2 cores (real-time ablation with bc_train, n = 8: 67.5 vs
    # 35.0 on counter circuit, 35.0 vs 15.0 on multi-strategy, --threads 1 vs 2).
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads of the agents (default 1)")
    # For --partner dizco: its real-time planner's sampler settings (RuntimeConfig's
    # async_world_sampler_steps / async_proposer_guidance; default one world-model step and no CFG
    # on the reward-to-go, which plan within a tick; --world-sampler-steps 4 --proposer-guidance 1.5
    # is the offline planner's, ~260 ms a plan in play; docs/agent_results.md).
    p.add_argument("--world-sampler-steps", type=int, default=None,
                   help="DiZCo's world-model sampler steps in real time (default: the shipped runtime's, 1)")
    p.add_argument("--proposer-guidance", type=float, default=None,
                   help="DiZCo's CFG weight on the reward-to-go in real time (default: the shipped runtime's, 1)")
    return p


def dizco_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The DiZCo runtime fields the command line sets (none: the shipped real-time planner)."""
    given = {"async_world_sampler_steps": args.world_sampler_steps, "async_proposer_guidance": args.proposer_guidance}
    return {k: v for k, v in given.items() if v is not None}


class _FirstThenFresh:
    """The partner loaded to validate the name plays the first game; later games get fresh ones."""

    def __init__(self, name: str, layout: str, agent: str, first: Any, settings: dict[str, Any] | None = None):
        self.name, self.layout, self.agent, self._first = name, layout, agent, first
        self.settings = settings or {}

    def __call__(self, agent: str, seed: int) -> Any:
        if self._first is not None and agent == self.agent:
            first, self._first = self._first, None
            return first
        return load_partner(self.name, self.layout, agent, seed, self.settings)


async def _serve(app, host: str, port: int) -> None:
    from aiohttp import web
    runner = web.AppRunner(app)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    bound = runner.addresses[0][1]
    shown = f"[{host}]" if ":" in host else host
    print(f"DiZCo live play: open http://{shown}:{bound}/ in a browser (Ctrl+C to stop)", flush=True)
    try:
        await asyncio.Event().wait()
    finally:
        await runner.cleanup()


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads < 1:
        print(f"dizco play: --threads must be >= 1, got {args.threads}", file=sys.stderr)
        return 2
    import torch
    torch.set_num_threads(args.threads)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        if args.list_partners:
            print("\n".join(available_partners(args.layout)))
            return 0
        game = GameConfig(layout=args.layout, horizon=args.horizon, fps=args.fps, human_seat=args.human_seat,
                          agent_budget_ms=args.agent_budget_ms, seed=args.seed)
        agent = "player_1" if args.human_seat == "player_0" else "player_0"
        settings = dizco_settings(args)
        first = load_partner(args.partner, args.layout, agent, args.seed, settings)
    except PartnerUnavailable as e:
        print(f"dizco play: {e}", file=sys.stderr)
        return 2
    except ValueError as e:   # unknown layout, bad fps, horizon or planner setting
        print(f"dizco play: {e}", file=sys.stderr)
        return 2
    if not _is_loopback(args.host):
        print(f"dizco play: warning: serving on {args.host}, reachable from other machines", file=sys.stderr)
    config = ServerConfig(game=game, partner=args.partner, record_dir=args.record, max_games=args.max_games,
                          async_partner=args.async_partner)
    app = create_app(config, _FirstThenFresh(args.partner, args.layout, agent, first, settings))
    try:
        asyncio.run(_serve(app, args.host, args.port))
    except KeyboardInterrupt:
        pass
    except OSError as e:   # port taken, address not on this machine
        print(f"dizco play: cannot serve on {args.host}:{args.port}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
