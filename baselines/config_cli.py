"""Command-line flags from a frozen config dataclass, and the command line that rebuilds a config.

Every training or data command of the project is one config dataclass; its flags are the
dataclass's fields (``episodes_per_partner`` -> ``--episodes-per-partner``), typed by the field's
annotation, so a new knob needs no argparse code:

- ``bool``           -> ``--x`` / ``--no-x``
- ``tuple[T, ...]``  -> ``--x v1 v2 ...`` (values parsed as T)
- ``int/float/str``  -> ``--x v``

``command_line`` is the inverse: the shortest command (non-default fields only, plus any named
in ``always``) that gives back the same config; shipped artifacts record it. ``module_command``
is the command line a ``python -m`` entry point was called with, which results and artifacts made
without a config dataclass record instead.
"""
from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import typing
from collections.abc import Iterable, Sequence
from typing import Any, TypeVar

C = TypeVar("C")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_flags(parser: argparse.ArgumentParser, cls: type) -> None:
    """One flag per field of the dataclass ``cls``, defaulting to the field's default."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind, default = hints[f.name], f.default
        if kind is bool:
            parser.add_argument(_flag(f.name), action=argparse.BooleanOptionalAction, default=default)
        elif typing.get_origin(kind) is tuple:
            item = typing.get_args(kind)[0]
            parser.add_argument(_flag(f.name), type=item, nargs="*", default=list(default),
                                metavar=item.__name__.upper())
        else:
            parser.add_argument(_flag(f.name), type=kind, default=default)


def from_args(cls: type[C], args: argparse.Namespace | dict[str, Any]) -> C:
    """Build ``cls`` from parsed flags (other attributes of ``args`` are ignored)."""
    ns = vars(args) if isinstance(args, argparse.Namespace) else args
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in ns.items() if k in names})


def command_line(prog: Iterable[str], cfg: Any, always: Iterable[str] = ("layout",)) -> str:
    """The shell command that rebuilds ``cfg`` with the flags of ``add_flags``."""
    defaults, keep, args = type(cfg)(), set(always), list(prog)
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if value == getattr(defaults, f.name) and f.name not in keep:
            continue
        if isinstance(value, bool):
            args.append(_flag(f.name) if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, tuple):
            args += [_flag(f.name), *map(str, value)]
        else:
            args += [_flag(f.name), str(value)]
    return shlex.join(args)


def module_command(module: str, argv: Sequence[str] | None = None, drop: Iterable[str] = ()) -> str:
    """``python -m MODULE ARGS``, shell-quoted: the call that reruns an entry point.

    ``argv`` is what its ``main`` was given (None: the process's own arguments); flags in ``drop``
    (ones that change no output, such as ``--no-progress``) are left out.
    """
    dropped = set(drop)
    args = [a for a in (sys.argv[1:] if argv is None else argv) if a not in dropped]
    return shlex.join(["python", "-m", module, *args])
