"""The ``dizco`` command: subcommands follow the pipeline (data -> train -> evaluate -> play)."""
from __future__ import annotations

import argparse
import sys


def _data_human(args: argparse.Namespace) -> int:
    from dizco_envs import human_data_cli
    forwarded = []
    if args.sdist:
        forwarded += ["--sdist", args.sdist]
    if args.out:
        forwarded += ["--out", args.out]
    return human_data_cli.main(forwarded)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dizco", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="build datasets")
    data_sub = data.add_subparsers(dest="dataset", required=True)
    human = data_sub.add_parser("human", help="convert the 2019 human-human Overcooked trials")
    human.add_argument("--sdist", help="path to the overcooked-ai 1.1.0 sdist (downloaded with pip if omitted)")
    human.add_argument("--out", help="output folder (default: the package's data folder)")
    human.set_defaults(func=_data_human)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
