"""Rebuild ``dizco_envs/data/human/`` from the PyPI sdist of ``overcooked-ai==1.1.0``.

    python -m dizco_envs.human_data_cli                       # pip-downloads the sdist
    python -m dizco_envs.human_data_cli --sdist overcooked_ai-1.1.0.tar.gz

The trials are pickles, and unpickling runs code, so the two files are checked against the
SHA-256 digests pinned below before they are read. After converting, every game is replayed
through the engine and (when the ``overcooked`` 0.2.1 package is installed) every recorded
transition is also stepped through the reference old dynamics: a step where the engine and the
reference disagree is an engine bug, and the command fails on one.
"""
from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

from .human_data import HUMAN_LAYOUT_NAMES, SPLITS, Game, classify, convert, replay, save_games
from .overcooked.constants import EVENT_TYPES
from .overcooked.engine import step
from .overcooked.layouts import load_layout
from .overcooked.state_dict import from_state_dict, to_state_dict

SDIST_REQUIREMENT = "overcooked-ai==1.1.0"
PIP_COMMAND = ("pip", "download", SDIST_REQUIREMENT, "--no-deps", "--no-binary", ":all:")
PICKLE_DIR = "src/overcooked_ai_py/data/human_data"
PICKLE_SHA256 = {
    "train": "28659cfd09ee033d82b56bed905b239f078877e1b09d1f1b916e4bc0480ca4fa",
    "test": "59979552a053f1efe762de976f37dd83e269d70d19b67613c61e856c86705666",
}
DEFAULT_OUT = Path(__file__).resolve().parent / "data" / "human"
REF_ACTIONS = ((0, -1), (0, 1), (1, 0), (-1, 0), (0, 0), "interact")

ATTRIBUTION = """# Human gameplay data: attribution

`counter_circuit_{{train,test}}.json.gz` hold the Counter Circuit games (`random3` in the source)
of the 2019 human-human Overcooked trials, converted from the legacy state format to the
reference `OvercookedState.to_dict()` format (see `dizco_envs/human_data.py` for the format and
every normalization).

- Source: `{pickle_dir}/clean_{{train,test}}_trials.pickle` in the PyPI sdist of
  `{req}` (overcooked_ai by HumanCompatibleAI, https://github.com/HumanCompatibleAI/overcooked_ai).
- SHA-256 of the pickles: train `{sha_train}`, test `{sha_test}`.
- Produced with:

      {pip}
      python -m dizco_envs.human_data_cli --sdist overcooked_ai-1.1.0.tar.gz

  (`python -m dizco_envs.human_data_cli` with no `--sdist` runs the `pip download` itself.)
- Contents: {summary}

## Citation

Micah Carroll, Rohin Shah, Mark K. Ho, Thomas L. Griffiths, Sanjit A. Seshia, Pieter Abbeel and
Anca Dragan. *On the Utility of Learning about Humans for Human-AI Coordination.* Advances in
Neural Information Processing Systems 32 (NeurIPS 2019). arXiv:1910.05789.

    @inproceedings{{carroll2019utility,
      title     = {{On the Utility of Learning about Humans for Human-AI Coordination}},
      author    = {{Carroll, Micah and Shah, Rohin and Ho, Mark K. and Griffiths, Thomas L. and
                   Seshia, Sanjit A. and Abbeel, Pieter and Dragan, Anca}},
      booktitle = {{Advances in Neural Information Processing Systems}},
      year      = {{2019}}
    }}

## Licence

overcooked_ai is released under the MIT License (the repository's `LICENSE` file is the
authoritative copy; the 1.1.0 sdist itself ships no licence file and its metadata says
"UNKNOWN"). The MIT permission notice:

    Permission is hereby granted, free of charge, to any person obtaining a copy of this
    software and associated documentation files (the "Software"), to deal in the Software
    without restriction, including without limitation the rights to use, copy, modify, merge,
    publish, distribute, sublicense, and/or sell copies of the Software, and to permit persons
    to whom the Software is furnished to do so, subject to the following conditions:

    The above copyright notice and this permission notice shall be included in all copies or
    substantial portions of the Software.

    THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR IMPLIED,
    INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY, FITNESS FOR A PARTICULAR
    PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE AUTHORS OR COPYRIGHT HOLDERS BE LIABLE
    FOR ANY CLAIM, DAMAGES OR OTHER LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR
    OTHERWISE, ARISING FROM, OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER
    DEALINGS IN THE SOFTWARE.
"""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def download_sdist(dest: Path) -> Path:
    """``pip download`` the sdist into ``dest``; returns the archive's path."""
    subprocess.run([sys.executable, "-m", *PIP_COMMAND, "-d", str(dest)], check=True)
    found = sorted(dest.glob("overcooked_ai-1.1.0.*"))
    if not found:
        raise FileNotFoundError(f"pip download left no overcooked_ai-1.1.0 archive in {dest}")
    return found[0]


def extract_pickles(sdist: Path, dest: Path) -> dict[str, Path]:
    """The two trials pickles of ``sdist`` (an archive or an unpacked folder), digest-checked."""
    out = {}
    for split in SPLITS:
        name = f"clean_{split}_trials.pickle"
        if sdist.is_dir():
            path = sdist / PICKLE_DIR / name
        else:
            with tarfile.open(sdist) as tar:
                member = next((m for m in tar.getmembers() if m.isfile() and m.name.endswith(f"{PICKLE_DIR}/{name}")),
                              None)
                if member is None:
                    raise FileNotFoundError(f"{sdist} has no {PICKLE_DIR}/{name}")
                path = dest / name
                with tar.extractfile(member) as src, open(path, "wb") as dst:   # type: ignore[union-attr]
                    shutil.copyfileobj(src, dst)
        if not path.is_file():
            raise FileNotFoundError(f"missing {path}")
        digest = _sha256(path)
        if digest != PICKLE_SHA256[split]:
            raise ValueError(f"{name}: SHA-256 {digest} is not the pinned {PICKLE_SHA256[split]}; "
                             f"refusing to unpickle an unknown file")
        out[split] = path
    return out


def reference_disagreements(game: Game) -> list[int]:
    """Steps t where the engine and ``overcooked`` 0.2.1 (old dynamics) disagree on states[t] -> t+1.

    Compared: the next state (as ``classify`` sees it), timestep, per-player sparse and shaped
    rewards, and the per-player event flags.
    """
    from overcooked.mdp.overcooked_mdp import OvercookedGridworld, OvercookedState

    layout = load_layout(game.layout)
    orders = [{"ingredients": ["onion"] * no + ["tomato"] * nt} for no, nt in layout.orders]
    mdp = OvercookedGridworld.from_grid(list(layout.grid), base_layout_params={
        "old_dynamics": True, "start_all_orders": orders})
    bad = []
    for t in range(game.num_steps):
        s = from_state_dict(layout, game.states[t])
        res = step(layout, s, game.joint_actions[t:t + 1].astype(np.int64), track_events=True)
        ours = to_state_dict(layout, s, 0)
        ref_state, info = mdp.get_state_transition(OvercookedState.from_dict(game.states[t]),
                                                   [REF_ACTIONS[a] for a in game.joint_actions[t]])
        ref = ref_state.to_dict()
        ref_sparse = [int(r) for r in info["sparse_reward_by_agent"]]
        ref_events = np.array([info["event_infos"][name] for name in EVENT_TYPES], bool).T   # (2, E)
        soups = (int(res.sparse.sum()) // layout.recipe_value, sum(ref_sparse) // layout.recipe_value)
        if (classify(layout, ours, ref, soups) or ref["timestep"] != ours["timestep"]
                or res.sparse[0].tolist() != ref_sparse
                or res.shaped[0].tolist() != [int(r) for r in info["shaped_reward_by_agent"]]
                or not np.array_equal(res.events[0], ref_events)):
            bad.append(t)
    return bad


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dizco_envs.human_data_cli", description=__doc__.split("\n")[0])
    ap.add_argument("--sdist", type=Path, help="overcooked_ai-1.1.0 sdist archive or unpacked folder "
                                               f"(default: `{' '.join(PIP_COMMAND)}` into a temp dir)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: the package data)")
    ap.add_argument("--layout", default="counter_circuit", choices=sorted(HUMAN_LAYOUT_NAMES))
    ap.add_argument("--no-reference-check", action="store_true",
                    help="skip stepping every transition through the overcooked 0.2.1 package")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        sdist = args.sdist if args.sdist is not None else download_sdist(Path(tmp))
        pickles = extract_pickles(sdist, Path(tmp))
        summary, total, matched, ref_bad = [], 0, 0, 0
        for split in SPLITS:
            games = convert(pickles[split], split, args.layout)
            path = args.out / f"{args.layout}_{split}.json.gz"
            save_games(games, path)
            steps = sum(g.num_steps for g in games)
            reports = [replay(g) for g in games]
            ok = sum(r.num_matched for r in reports)
            total, matched = total + steps, matched + ok
            kinds = {k: sum(r.kind_counts[k] for r in reports) for k in reports[0].kind_counts}
            notes = {k: sum(g.conversion_notes[k] for g in games) for k in games[0].conversion_notes}
            print(f"{split}: {len(games)} games, {steps} steps -> {path.name} ({path.stat().st_size:,} bytes); "
                  f"replay matches {ok}/{steps} steps ({ok / steps:.2%})")
            print(f"  mismatch kinds: {kinds}")
            print(f"  conversion notes: {notes}")
            summary.append(f"{split} {len(games)} games / {steps} steps")
            if not args.no_reference_check:
                try:
                    bad = {g.game_id: reference_disagreements(g) for g in games}
                except ImportError:
                    print("  reference check skipped: the overcooked 0.2.1 package is not installed")
                else:
                    n = sum(len(v) for v in bad.values())
                    ref_bad += n
                    print(f"  engine vs overcooked 0.2.1: {n} disagreeing steps"
                          + "".join(f"\n    {gid}: steps {v[:10]}" for gid, v in bad.items() if v))
        (args.out / "ATTRIBUTION.md").write_text(ATTRIBUTION.format(
            pickle_dir=PICKLE_DIR, req=SDIST_REQUIREMENT, sha_train=PICKLE_SHA256["train"],
            sha_test=PICKLE_SHA256["test"], pip=" ".join(PIP_COMMAND), summary="; ".join(summary) + "."))
    print(f"total: {total} steps, replay match rate {matched / total:.4%}")
    return 1 if ref_bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
