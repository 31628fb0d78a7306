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
import runpy
import sys
from typing import Callable


def _human(rest: list[str]) -> int:
    from dizco_envs import human_data_cli
    return human_data_cli.main(rest)


def _dizco_data(rest: list[str]) -> int:
    from dizco_agent import dataset
    return dataset.main(rest)


def _dagger(rest: list[str]) -> int:
    from dizco_agent import dagger
    return dagger.main(rest)


def _driving_data(rest: list[str]) -> int:
    from dizco_agent.driving import dataset
    return dataset.main(rest)


def _driving_world_model(rest: list[str]) -> int:
    from dizco_agent.driving import train
    return train.main(rest)


def _driving_ppo(rest: list[str]) -> int:
    from dizco_agent.driving import ppo
    return ppo.main(rest)


def _family(rest: list[str]) -> int:
    from baselines import families
    return families.main(rest)


def _bc(rest: list[str]) -> int:
    from baselines import bc
    return bc.main(rest)


def _models(rest: list[str]) -> int:
    from dizco_agent import train_models
    return train_models.main(rest)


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
    "data": {"human": _human, "dizco": _dizco_data, "dagger": _dagger, "driving": _driving_data},
    "train": {"family": _family, "bc": _bc, "manifest": _manifest, "models": _models,
              "driving": _driving_world_model, "driving_ppo": _driving_ppo},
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
