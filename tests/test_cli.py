"""The ``dizco`` command dispatches to the module that owns each pipeline step."""
from __future__ import annotations

import pytest

from dizco_agent import cli


def test_help_lists_the_pipeline(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    for word in ("data", "train", "evaluate"):
        assert word in out


def test_unknown_step_is_rejected(capsys):
    with pytest.raises(SystemExit):
        cli.main(["train", "alchemy"])
    assert "invalid choice: 'alchemy'" in capsys.readouterr().err


def test_evaluate_forwards_to_a_benchmark(tmp_path, capsys):
    code = cli.main(["evaluate", "env_speed", "--seconds", "0.02", "--num-envs", "4"])
    assert code == 0 and "ours_pettingzoo_step" in capsys.readouterr().out


def test_train_manifest_lists_partners(capsys, tmp_path, monkeypatch):
    from baselines import registry
    monkeypatch.setattr(registry, "_manifest_path", lambda layout: tmp_path / "population.json")
    assert cli.main(["train", "manifest", "--layout", "counter_circuit"]) == 0
    out = capsys.readouterr().out
    assert "bc_train" in out and "human_proxy" not in out


def test_data_dagger_forwards_to_the_dagger_module(capsys):
    with pytest.raises(SystemExit):
        cli.main(["data", "dagger", "--help"])
    out = capsys.readouterr().out
    assert "--learner-max-steps" in out and "--expert-steps" in out
    with pytest.raises(SystemExit):
        cli.main(["data", "dagger", "--layout", "counter_circuit"])   # --out is required
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("argv, flag", [(["data", "driving"], "--keep-lane-frac"),
                                        (["train", "driving"], "--export"),
                                        (["train", "driving_ppo"], "--n-envs")])
def test_driving_steps_forward_to_their_modules(argv, flag, capsys):
    with pytest.raises(SystemExit):
        cli.main([*argv, "--help"])
    assert flag in capsys.readouterr().out


@pytest.mark.parametrize("command, step", [(c, s) for c, steps in cli.COMMANDS.items() for s in steps])
def test_every_step_reaches_a_module_with_its_own_help(command, step, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([command, step, "--help"])
    assert e.value.code == 0 and "usage:" in capsys.readouterr().out
