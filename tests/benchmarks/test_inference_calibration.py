"""The inference calibration scores the planner's forecast of a left-out partner, per temperature."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks import inference_calibration as ic


def _two_hypotheses(stranger: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Hypothesis 0 plays action 0 with p = 0.9, hypothesis 1 action 1; ``stranger`` the actions seen."""
    one = np.full((2, 6), 0.02)
    one[0, 0] = one[1, 1] = 0.9
    return np.repeat(one[None], len(stranger), axis=0), [np.array([a]) for a in stranger]


def test_a_stranger_between_two_hypotheses_is_forecast_best_by_a_flat_posterior():
    rng = np.random.default_rng(0)
    probs, seen = _two_hypotheses(rng.integers(2, size=400))          # half one, half the other
    rows = ic.score_temperatures(probs, seen, [1.0, 64.0], window=32, top_k=2)
    sharp, flat = rows
    assert sharp["steps"] == flat["steps"] == 399                      # step 0 has no evidence
    assert flat["log_predictive"] > sharp["log_predictive"] + 0.2
    assert flat["mean_top_weight"] < 0.7 < sharp["mean_top_weight"]
    # the forecast by hand at the last step, T = 64: the window's tempered posterior over the two
    lik = np.array([p[:, a].sum(axis=1) for p, a in zip(probs, seen)])
    z = np.log(lik[-33:-1]).sum(axis=0) / 64
    w = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
    assert np.isclose(np.log(w @ probs[-1][:, seen[-1][0]]), rows[1]["log_predictive"] * 399
                      - ic.score_temperatures(probs[:-1], seen[:-1], [64.0], 32, 2)[0]["log_predictive"] * 398)


def test_a_stranger_that_is_one_hypothesis_is_forecast_best_by_the_sharp_posterior():
    probs, seen = _two_hypotheses(np.zeros(200, np.int64))
    sharp, flat = ic.score_temperatures(probs, seen, [1.0, 64.0], window=32, top_k=2)
    assert sharp["log_predictive"] > flat["log_predictive"]
    assert sharp["top1_accuracy"] == flat["top1_accuracy"] == 1.0


def test_calibrate_plays_the_partner_left_out_and_pairs_every_temperature():
    out = ic.calibrate("counter_circuit", "bc_train", "scripted_counter_passer", episodes=1, seed=0,
                       temperatures=[1.0, 8.0], horizon=30, progress=False)
    assert out["hypotheses"] == len(ic.registry.training_population("counter_circuit")) - 1
    first, second = out["rows"]
    assert first["paired_vs_first"] == 0.0 and first["paired_vs_first_se"] == 0.0
    assert np.isclose(second["paired_vs_first"], second["log_predictive"] - first["log_predictive"])
    assert all(r["log_predictive"] < 0 and 0 < r["mean_top_weight"] <= 1 for r in out["rows"])
    assert out["best_temperature"] in (1.0, 8.0)
    assert 0.0 <= out["repeat_last_accuracy"] <= 1.0


@pytest.mark.parametrize("partner, message", [("human_proxy", "held out"), ("scripted_lazy_nobody", "not a training")])
def test_calibrate_refuses_held_out_and_unknown_partners(partner, message):
    with pytest.raises(ValueError, match=message):
        ic.calibrate("counter_circuit", partner, "scripted_counter_passer", episodes=1, seed=0,
                     temperatures=[1.0], horizon=5, progress=False)
