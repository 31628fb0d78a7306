"""The ``dizco`` command: subcommands follow the pipeline (data -> train -> evaluate -> play).

    dizco data human                         convert the 2019 human trials (shipped already)
    dizco data dizco --layout L              roll out the expert with every training partner
    dizco data dagger --layout L --out DIR   the proposer drives, the expert takes over (DAgger)
    dizco data driving --out DIR             tree-search expert episodes on the two-vehicle merge
    dizco train family F --layout L          a PPO family: selfplay, fcp, ppo_bc, mep, comedi, expert
    dizco train bc --all                     the BC policies and the held-out human proxy
    dizco train manifest --layout L          (re)write the training-population manifest
    dizco train models --layout L --model M  the DiZCo world model / action proposer / state value
    dizco train driving --data DIR ...       the merge's trajectory world model
    dizco train driving_ppo                  the merge's PPO baseline (trained on 2 vehicles)
    dizco evaluate B [args]                  a benchmark: crossplay, env_speed, ... (python -m benchmarks.B)
    dizco play --partner P [--record DIR]    play live in the browser with an agent

Each subcommand forwards its remaining arguments to the module that owns the step, so
``dizco train family selfplay --help`` shows that module's own options.
"""
from __future__ import annotations

import argparse
import importlib
import runpy
import sys
from typing import Callable


def _forward(module: str) -> Callable[[list[str]], int]:
    """A step that hands its arguments to ``module.main``, imported only when the step runs (the
    floors above the envs load torch and SB3, which ``dizco data human`` does not need)."""
    def run(rest: list[str]) -> int:
        return importlib.import_module(module).main(rest)
    run.__name__ = f"forward_{module.rsplit('.', 1)[-1]}"
    return run


def _manifest(rest: list[str]) -> int:
    from baselines import registry
    return registry.main(rest + ["--write-manifest"])


def _play(rest: list[str]) -> int:
    from dizco_agent.live import cli as live_cli
    return live_cli.main(rest)


def _evaluate(args: argparse.Namespace) -> int:
    # Benchmarks are the top floor: launch them by module name, as `python -m` would.
    sys.argv = [f"benchmarks.{args.benchmark}", *args.rest]
    try:
        runpy.run_module(f"benchmarks.{args.benchmark}", run_name="__main__")
    except SystemExit as e:
        return int(e.code or 0)
    return 0


COMMANDS: dict[str, dict[str, Callable[[list[str]], int]]] = {
    "data": {"human": _forward("dizco_envs.human_data_cli"), "dizco": _forward("dizco_agent.dataset"),
             "dagger": _forward("dizco_agent.dagger"), "driving": _forward("dizco_agent.driving.dataset")},
    "train": {"family": _forward("baselines.families"), "bc": _forward("baselines.bc"), "manifest": _manifest,
              "models": _forward("dizco_agent.train_models"), "driving": _forward("dizco_agent.driving.train"),
              "driving_ppo": _forward("dizco_agent.driving.ppo")},
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dizco", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for command, steps in COMMANDS.items():
        p = sub.add_parser(command, help=f"{command} steps: {', '.join(steps)}")
        p.add_argument("step", choices=sorted(steps))
        p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of that step")
        p.set_defaults(func=lambda a, c=command: int(COMMANDS[c][a.step](a.rest) or 0))
    ev = sub.add_parser("evaluate", help="run a benchmark (python -m benchmarks.NAME)")
    ev.add_argument("benchmark", help="crossplay, env_speed, ...")
    ev.add_argument("rest", nargs=argparse.REMAINDER)
    ev.set_defaults(func=_evaluate)
    # Listed for --help only: main() hands `play ...` to the live-play CLI before parsing, since
    # argparse's REMAINDER does not capture a subcommand's leading --options.
    sub.add_parser("play", help="play Overcooked live in the browser with an agent (dizco play --help)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["play"]:
        return _play(argv[1:])
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
