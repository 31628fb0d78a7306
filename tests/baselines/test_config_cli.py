"""Config dataclass <-> command line: flags come from the fields, and a recorded command rebuilds its config."""
from __future__ import annotations

import argparse
import shlex
from dataclasses import dataclass

import pytest

from baselines import config_cli
from baselines.gamma import GammaVAEConfig
from baselines.gamma_data import DataConfig as GammaDataConfig
from baselines.ppo import PPOConfig
from baselines.ppo import command_line as ppo_command_line
from baselines.ppo import parse_args as ppo_parse_args


@dataclass(frozen=True)
class Knobs:
    layout: str = "counter_circuit"
    steps: int = 10
    lr: float = 1e-3
    hidden: tuple[int, ...] = (64, 64)
    names: tuple[str, ...] = ()
    shuffle: bool = True
    verbose: bool = False


def _parse(cls, argv: list[str]):
    parser = argparse.ArgumentParser()
    config_cli.add_flags(parser, cls)
    return config_cli.from_args(cls, parser.parse_args(argv))


def test_flags_are_typed_by_the_annotation():
    cfg = _parse(Knobs, ["--steps", "7", "--lr", "0.5", "--hidden", "3", "4", "5", "--names", "a", "b",
                         "--no-shuffle", "--verbose"])
    assert cfg == Knobs(steps=7, lr=0.5, hidden=(3, 4, 5), names=("a", "b"), shuffle=False, verbose=True)
    assert isinstance(cfg.hidden, tuple) and all(isinstance(h, int) for h in cfg.hidden)
    assert _parse(Knobs, []) == Knobs()


def test_bad_values_are_refused():
    with pytest.raises(SystemExit):
        _parse(Knobs, ["--steps", "seven"])
    with pytest.raises(SystemExit):
        _parse(Knobs, ["--hidden", "3", "x"])


def test_command_line_is_minimal_and_round_trips():
    cfg = Knobs(steps=3, hidden=(8,), shuffle=False, verbose=True)
    line = config_cli.command_line(["prog"], cfg)
    assert line == "prog --layout counter_circuit --steps 3 --hidden 8 --no-shuffle --verbose"
    assert _parse(Knobs, shlex.split(line)[1:]) == cfg
    assert config_cli.command_line(["prog"], Knobs(), always=()) == "prog"


@pytest.mark.parametrize("cfg", [
    GammaVAEConfig(layout="multi_strategy", ha=True, steps=12),
    GammaDataConfig(names=("sp_s0", "bc_train"), seed=3),
])
def test_gamma_configs_round_trip(cfg):
    line = config_cli.command_line(["prog"], cfg)
    assert _parse(type(cfg), shlex.split(line)[1:]) == cfg


def test_ppo_records_a_command_that_rebuilds_its_config():
    cfg = PPOConfig(layout="multi_strategy", name="fcp_s1", hidden=(64, 32), snapshots=(1.0,))
    line = ppo_command_line(cfg)
    assert line.startswith("python -m baselines.ppo --layout multi_strategy --name fcp_s1")
    assert ppo_parse_args(shlex.split(line)[3:]) == cfg


def test_module_command_quotes_drops_and_reads_the_process_arguments(monkeypatch):
    got = config_cli.module_command("benchmarks.driving", ["--json", "a b.json", "--no-progress", "--seed", "3"],
                                    drop=("--no-progress",))
    assert got == "python -m benchmarks.driving --json 'a b.json' --seed 3"
    assert shlex.split(got)[3:] == ["--json", "a b.json", "--seed", "3"]
    monkeypatch.setattr("sys.argv", ["driving.py", "--episodes", "2"])
    assert config_cli.module_command("benchmarks.driving") == "python -m benchmarks.driving --episodes 2"
    assert config_cli.module_command("benchmarks.driving", []) == "python -m benchmarks.driving"
