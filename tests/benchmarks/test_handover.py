"""``python -m benchmarks.handover``: who plays each half, the pairing of its cells, bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.policy import PolicyBase
from benchmarks import handover


class Constant(PolicyBase):
    def __init__(self, action: int):
        self.name, self.action, self.resets = f"always{action}", action, 0

    def reset(self) -> None:
        self.resets += 1

    def act_batch(self, observations):
        return np.full(len(observations), self.action, np.int64)


def test_the_second_player_takes_the_seat_at_the_switch_freshly_reset():
    a, b = Constant(0), Constant(4)
    h = handover.Handover(a, b, at=3)
    h.reset()
    played = [int(h.act_batch(np.zeros((1, 2)))[0]) for _ in range(6)]
    assert played == [0, 0, 0, 4, 4, 4]
    assert (a.resets, b.resets) == (1, 1)
    h.reset()                                   # a new episode: the first player again
    assert int(h.act_batch(np.zeros((1, 2)))[0]) == 0 and a.resets == 2
    with pytest.raises(ValueError, match="handover step"):
        handover.Handover(a, b, at=-1)


def test_cells_with_the_same_first_player_share_their_first_halves(tmp_path):
    out = tmp_path / "h.json"
    handover.main(["--layout", "counter_circuit", "--first", "scripted_onion_first", "--second",
                   "scripted_counter_passer", "--steps", "80", "--at", "40", "--episodes", "1",
                   "--json", str(out)])
    doc = json.loads(out.read_text())
    cells = {(c["first"], c["second"]): c for c in doc["cells"]}
    assert len(cells) == 4 and all(c["episodes"] == 2 for c in cells.values())   # one game per seat
    a, b = "scripted_onion_first", "scripted_counter_passer"
    assert cells[a, a]["first_half"] == cells[a, b]["first_half"]      # same seeds, same first player
    assert cells[b, a]["first_half"] == cells[b, b]["first_half"]
    for c in cells.values():
        assert c["total_mean"] == pytest.approx(c["first_half_mean"] + c["second_half_mean"])
    assert "whole game" in handover.markdown(doc)
    assert doc["command"].startswith("python -m benchmarks.handover --layout counter_circuit --first")


def test_held_out_partners_and_bad_switches_are_refused():
    with pytest.raises(ValueError, match="held out"):
        handover.handover("counter_circuit", "scripted_lazy", "scripted_noisy", "human_proxy", 20, 1, 0, 40)
    with pytest.raises(ValueError, match="strictly inside"):
        handover.handover("counter_circuit", "scripted_lazy", "scripted_noisy", "bc_train", 40, 1, 0, 40)
    with pytest.raises(SystemExit, match="strictly inside"):
        handover.main(["--second", "scripted_lazy", "--at", "0", "--steps", "10"])
