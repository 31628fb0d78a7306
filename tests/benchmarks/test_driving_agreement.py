"""``python -m benchmarks.driving_agreement``: the override's cause on built scenes, and a short run."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import driving_agreement
from benchmarks.driving_agreement import override_cause, summarise
from dizco_agent.driving.safety import SafetyRule


def _car(x, y, vx):
    return np.array([1.0, x, y, vx, 0.0, 1.0, 0.0])


def test_an_override_is_blamed_on_the_ramp_only_when_the_action_passes_without_it():
    faster, idle = _car(130, 4, 30), _car(126, 4, 26)               # the ego's 1 s outcomes, right lane
    paths = {1: idle, 3: faster}
    ramp_car = _car(150, 8, 20)                                     # on the ramp, ahead, slower
    assert override_cause(paths, ramp_car[None], 3, SafetyRule(ttc=4.0)) == "ramp"
    slow_ahead = _car(150, 4, 20)                                   # the same car in the right lane
    assert override_cause(paths, np.stack([ramp_car, slow_ahead]), 3, SafetyRule(ttc=4.0)) == "traffic"
    assert override_cause(paths, slow_ahead[None], 3, SafetyRule(ttc=4.0)) == "traffic"
    far_ahead = _car(400, 4, 29)                                    # a highway car that does not block
    assert override_cause(paths, np.stack([ramp_car, far_ahead]), 3, SafetyRule(ttc=4.0)) == "ramp"


def test_summary_shares_add_up():
    recs = [{"model": 3, "played": 1, "expert": 3, "speed": 25.0, "cause": "ramp"},
            {"model": 3, "played": 4, "expert": 1, "speed": 24.0, "cause": "traffic"},
            {"model": 1, "played": 1, "expert": 1, "speed": 20.0, "cause": None},
            {"model": 0, "played": 0, "expert": 3, "speed": 21.0, "cause": None}]
    r = summarise(8, recs)
    assert (r["decisions"], r["model_agrees"], r["played_agrees"], r["overridden"]) == (4, 0.5, 0.25, 0.5)
    assert (r["overridden_expert_choice"], r["overridden_by_ramp"], r["overridden_by_traffic"]) == (0.25, 0.25, 0.25)
    assert r["speed"] == pytest.approx(22.5)
    assert r["triples"][0]["share"] == 0.25 and len(r["triples"]) == 4


@pytest.mark.parametrize("ttc, braking", [(0.0, []), (4.0, []),
                                         (4.0, ["--safety-brake-gap", "5", "--safety-strict-lane-change"])])
def test_short_run(tmp_path, capsys, ttc, braking):
    out = tmp_path / "agreement.json"
    assert driving_agreement.main(["--n-vehicles", "2", "--episodes", "1", "--horizon", "4", "--budget", "5",
                                   "--safety-ttc", str(ttc), *braking, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["command"].startswith("python -m benchmarks.driving_agreement --n-vehicles 2")
    assert doc["safety"] == {"ttc": ttc, "brake_gap": 5.0 if braking else 0.0, "strict_lane_change": bool(braking)}
    (row,) = doc["rows"]
    assert row["decisions"] >= 1 and 0.0 <= row["model_agrees"] <= 1.0
    assert row["overridden_by_ramp"] + row["overridden_by_traffic"] == pytest.approx(row["overridden"])
    if ttc == 0.0:                       # no filter: the planner plays the model's match
        assert row["overridden"] == 0.0 and row["played_agrees"] == row["model_agrees"]
    assert "model=expert" in capsys.readouterr().out


def test_bad_arguments(capsys):
    assert driving_agreement.main(["--n-vehicles", "11"]) == 2
    assert "n_vehicles" in capsys.readouterr().err
    assert driving_agreement.main(["--safety-ttc", "-1"]) == 2
    assert "ttc must be >= 0" in capsys.readouterr().err
    assert driving_agreement.main(["--safety-strict-lane-change"]) == 2
    assert "strict_lane_change needs brake_gap" in capsys.readouterr().err
