"""The proposer-agreement benchmark: its scoring on known plans, and a run on a tiny trained proposer."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import proposer_agreement
from dizco_agent import train_models
from tests.agent.test_train_models import PARTNERS, tiny_workspace


def test_agreement_scores_first_actions_prefixes_majorities_and_any():
    labels = np.array([[1, 2, 3, 4], [0, 0, 0, 0]])
    plans = np.array([[[1, 2, 0, 0], [3, 2, 3, 4], [3, 0, 0, 0]],     # majority 3 (wrong), one sample right
                      [[0, 0, 0, 0], [0, 1, 1, 1], [2, 2, 2, 2]]])    # majority 0 (samples 0 and 1: right)
    r = proposer_agreement.agreement(plans, labels)
    assert r["first"] == pytest.approx(3 / 6)
    assert r["first4"] == pytest.approx((2 + 3 + 0 + 4 + 1 + 0) / 24)
    assert r["mode"] == pytest.approx(1 / 2) and r["any"] == 1.0
    # a three-way tie goes to the earliest sample
    assert proposer_agreement.agreement(np.array([[[5], [4], [3]]]), np.array([[5]]))["mode"] == 1.0
    with pytest.raises(ValueError, match=r"\(W, I, H\)"):
        proposer_agreement.agreement(plans[0], labels)


def test_proposer_agreement_runs_on_a_tiny_proposer(tmp_path, monkeypatch):
    workspace = tiny_workspace(tmp_path, monkeypatch, PARTNERS, "runs/counter_circuit/data")
    assert train_models.main(["--layout", "counter_circuit", "--model", "proposer", "--steps", "2"]) == 0
    monkeypatch.setattr(proposer_agreement, "CHECKPOINTS", workspace / "ckpt")
    out = workspace / "agreement.json"
    assert proposer_agreement.main(["--layout", "counter_circuit", "--data", "runs/counter_circuit/data",
                                    "--windows", "6", "--samples", "3", "--variants", "default", "rtg60",
                                    "--json", str(out), "--no-progress"]) == 0
    r = json.loads(out.read_text())
    assert [row["variant"] for row in r["rows"]] == ["default", "rtg60"] and r["windows"] == 6
    for row in r["rows"]:
        assert 0 <= row["first"] <= row["any"] <= 1 and 0 <= row["mode"] <= row["any"]
    assert "--model proposer" in r["model_command"] and "--variants default rtg60" in r["command"]
    # the same seed gives the same samples
    again = proposer_agreement.proposer_agreement("counter_circuit", "runs/counter_circuit/data", windows=6,
                                                  samples=3, variants=("default", "rtg60"), progress=False)
    assert again["rows"] == r["rows"]
    with pytest.raises(ValueError, match="unknown variant"):
        proposer_agreement.proposer_agreement("counter_circuit", "runs/counter_circuit/data", variants=("fast",))


def test_situations_find_a_near_partner_and_a_still_ego():
    states = np.zeros((2, 4, 3, 26), np.float32)
    states[0, 0, 0, 0] = states[0, 1, 1, 1] = 1        # ego at (0, 0), partner at (1, 1): 2 cells
    states[1, 0, 0, 0] = states[1, 3, 2, 1] = 1        # partner at (3, 2): 5 cells
    histories = np.repeat(states[:, None], 5, axis=1)  # window 0 never moved
    histories[1, -2, 0, 0, 0], histories[1, -2, 1, 0, 0] = 0, 1   # window 1 moved one step ago
    m = proposer_agreement.situations(states, histories)
    assert m["near"].tolist() == [True, False] and m["still"].tolist() == [True, False]
    assert not m["parked"].any()                          # 5 states cannot show PARKED_STEPS still steps
    parked = proposer_agreement.PARKED_STEPS
    long = np.repeat(states[:, None], parked + 1, axis=1)
    long[1, 0, 3, 2, 1], long[1, 0, 2, 2, 1] = 0, 1       # window 1's partner moved PARKED_STEPS steps ago
    m = proposer_agreement.situations(states, long)
    assert m["parked"].tolist() == [True, False] and m["still"].tolist() == [True, True]   # no ego moved
    r = proposer_agreement.agreement(np.array([[[1]], [[2]]]), np.array([[1], [3]]), masks=m)
    assert (r["first_near"], r["first_far"], r["first_still"], r["first_parked"]) == (1.0, 0.0, 0.5, 1.0)
    assert r["windows_near"] == 1 and r["windows_still"] == 2 and r["windows_parked"] == 1
