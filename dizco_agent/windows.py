"""``WindowDataset``: training windows cut from the DiZCo dataset's shards (no torch needed).

A window starts at step t of an episode: the state s_t, the history s_{t-N..t}, the future
s_{t+1..t+H}, the ego actions a_t..a_{t+H-1}, the partner id and the reward still to come.

Shards of ``dizco_agent.dagger`` also hold, per step, the expert's action at that state
(``ego_label``; NO_LABEL where it gave none) beside the action played (a learner played some).
The world model learns the played actions of every window (each transition is real, whoever
chose the action); the proposer imitates the expert, so with ``expert_labels=True``
``ego_actions`` are the expert's labels, a window starts only on a labelled step, and
``label_mask`` (H,) marks the labelled steps of its plan. In the expert's own data every step
is labelled with the action played.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from dizco_envs.overcooked.layouts import load_layout

from .config import DYNAMIC_CHANNELS
from .dataset import NO_LABEL, PAD_ACTION, full_planes


def shard_paths(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """The shards of a folder, a single shard, or several of either (e.g. expert data + DAgger rounds)."""
    items = [source] if isinstance(source, (str, Path)) else list(source)
    out: list[Path] = []
    for item in items:
        p = Path(item)
        out.extend(sorted(p.glob("p*_s*.npz")) if p.is_dir() else [p])
    return out


class WindowDataset:
    """Training windows (s_t, s_{t-N..t}, s_{t+1..t+H}, a_t..a_{t+H-1}, partner, reward-to-go).

    Windows start at every step t of every episode (only labelled steps with ``expert_labels``).
    A window never crosses an episode end: with ``pad_end`` (default) steps past the end
    repeat the final state s_T, the ego actions there are STAY and ``mask`` (H,) is False for
    them; with ``pad_end=False`` windows that would cross the end are skipped (the last H steps
    of an episode start no window). History before the episode start repeats s_0. All shards
    are held in memory (uint8).

    ``__getitem__`` returns numpy arrays: ``state`` (W, H, 26) float32, ``history``
    (N+1, W, H, 26), ``future`` (H, 20, W, H), ``ego_actions`` (H,) int64, ``mask`` (H,) bool,
    ``ego_actions`` are the expert's labels with ``expert_labels`` (played actions where a step
    has none), ``label_mask`` (H,) bool (the step has an expert label; past the end: as before,
    the STAY padding counts), ``rewards`` (H,) float32 (team reward of each future transition),
    ``partner_id`` int, ``rtg`` float (team reward from t to the episode end), ``timestep`` int.
    ``batch(indices)`` returns the same keys stacked, built in one vectorized pass.
    """

    def __init__(self, shards: Sequence[str | Path] | str | Path, horizon: int = 32, history: int = 4,
                 pad_end: bool = True, expert_labels: bool = False, _arrays: dict | None = None):
        self.horizon, self.history, self.pad_end = int(horizon), int(history), bool(pad_end)
        self.expert_labels = bool(expert_labels)
        self._arrays = _arrays if _arrays is not None else self._load(shards)
        self.layout = load_layout(self._arrays["layout"])
        self.num_steps = self._arrays["reward"].shape[1]
        starts = self.num_steps if pad_end else self.num_steps - self.horizon + 1   # window starts per episode
        if starts <= 0:
            raise ValueError(f"episodes of {self.num_steps} steps are shorter than the horizon {self.horizon}")
        ep = np.repeat(np.arange(self.num_episodes), starts)
        t = np.tile(np.arange(starts), self.num_episodes)
        if self.expert_labels:
            keep = self._arrays["ego_label"][ep, t] != NO_LABEL
            ep, t = ep[keep], t[keep]
        self._ep, self._t = ep, t

    @staticmethod
    def _load(shards) -> dict:
        paths = shard_paths(shards)
        if not paths:
            raise ValueError("no shards given")
        keys = ("planes", "ego_action", "reward", "partner_id", "ego_seat", "ego_label")
        parts: dict[str, list] = {k: [] for k in keys}
        layout = None
        for path in paths:
            with np.load(path) as z:
                meta = json.loads(str(z["meta"]))
                if layout is not None and meta["layout"] != layout:
                    raise ValueError(f"shard {path} is of layout {meta['layout']!r}, not {layout!r}")
                if tuple(meta["dynamic_channels"]) != DYNAMIC_CHANNELS:
                    raise ValueError(f"shard {path} stores another channel order")
                layout = meta["layout"]
                for k in keys[:-1]:
                    parts[k].append(z[k])
                if "ego_label" in z.files:
                    label = z["ego_label"]
                elif "ego_expert" in z.files:     # DAgger data labelled on the expert's own steps only
                    label = np.where(z["ego_expert"], z["ego_action"], NO_LABEL).astype(np.uint8)
                else:                             # the expert's own data: every action is a label
                    label = z["ego_action"]
                parts["ego_label"].append(label)
        if len({p.shape[1] for p in parts["reward"]}) > 1:
            raise ValueError("shards hold episodes of different lengths; use one horizon per dataset")
        arrays = {k: np.concatenate(v) for k, v in parts.items()}
        reward = arrays["reward"].astype(np.float32)
        arrays["rtg"] = np.cumsum(reward[:, ::-1], axis=1)[:, ::-1].copy()   # sum of reward[t:]
        arrays["layout"] = layout
        return arrays

    @property
    def num_episodes(self) -> int:
        return self._arrays["reward"].shape[0]

    @property
    def partner_ids(self) -> np.ndarray:
        """(E,) partner id of each episode."""
        return self._arrays["partner_id"].astype(np.int64)

    def __len__(self) -> int:
        return self._ep.size

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        out = self.batch(np.array([i % len(self)]))
        return {k: (v[0].item() if v.ndim == 1 and k in ("partner_id", "rtg", "timestep") else v[0])
                for k, v in out.items()}

    def batch(self, indices: np.ndarray) -> dict[str, np.ndarray]:
        a, lay = self._arrays, self.layout
        idx = np.asarray(indices, np.int64)
        e, t = self._ep[idx][:, None], self._t[idx][:, None]
        last = self.num_steps                                              # index of s_T
        hist_t = np.maximum(t - self.history + np.arange(self.history + 1), 0)
        k = np.arange(self.horizon)
        fut_t = np.minimum(t + 1 + k, last)
        act_t = t + k
        mask = act_t < last
        act_t = np.minimum(act_t, last - 1)
        history = full_planes(lay, a["planes"][e, hist_t])
        label = a["ego_label"][e, act_t]
        labelled = ~mask | (label != NO_LABEL)
        played = a["ego_action"][e, act_t]
        actions = np.where(labelled, label, played) if self.expert_labels else played
        return {
            "state": history[:, -1].copy(),
            "history": history,
            "future": a["planes"][e, fut_t].astype(np.float32),
            "ego_actions": np.where(mask, actions, PAD_ACTION).astype(np.int64),
            "mask": mask,
            "label_mask": labelled,
            "rewards": np.where(mask, a["reward"][e, act_t], 0).astype(np.float32),
            "partner_id": a["partner_id"][e[:, 0]].astype(np.int64),
            "rtg": a["rtg"][e[:, 0], t[:, 0]].astype(np.float32),
            "timestep": t[:, 0].copy(),
        }

    def subset(self, episodes: np.ndarray) -> "WindowDataset":
        """A dataset over the given episodes only (arrays are copied, the rest shared)."""
        ep = np.asarray(episodes, np.int64)
        arrays = {k: (v[ep] if isinstance(v, np.ndarray) else v) for k, v in self._arrays.items()}
        return WindowDataset(None, self.horizon, self.history, self.pad_end, self.expert_labels, _arrays=arrays)

    def _window_shape(self) -> tuple:
        return (self.layout.name, self.num_steps, self.horizon, self.history, self.pad_end, self.expert_labels)

    @classmethod
    def concat(cls, parts: Sequence["WindowDataset"]) -> "WindowDataset":
        """One dataset over the episodes of several (same layout, episode length and window shape)."""
        first = parts[0]
        if any(p._window_shape() != first._window_shape() for p in parts[1:]):
            raise ValueError("datasets to concatenate differ in layout, episode length or window shape")
        arrays = {k: (np.concatenate([p._arrays[k] for p in parts]) if isinstance(v, np.ndarray) else v)
                  for k, v in first._arrays.items()}
        return cls(None, first.horizon, first.history, first.pad_end, first.expert_labels, _arrays=arrays)

    def split(self, held_out_frac: float = 0.1, seed: int = 0) -> tuple["WindowDataset", "WindowDataset"]:
        """(train, held-out) by whole episodes, the fraction taken within each partner (seeded)."""
        if not 0 <= held_out_frac < 1:
            raise ValueError(f"held_out_frac must be in [0, 1), got {held_out_frac}")
        rng = np.random.default_rng(seed)
        held = []
        for pid in np.unique(self.partner_ids):
            eps = np.flatnonzero(self.partner_ids == pid)
            n = int(round(held_out_frac * eps.size))
            if held_out_frac > 0 and eps.size > 1:
                n = min(max(n, 1), eps.size - 1)
            held.extend(rng.permutation(eps)[:n])
        held_mask = np.zeros(self.num_episodes, bool)
        held_mask[held] = True
        return self.subset(np.flatnonzero(~held_mask)), self.subset(np.flatnonzero(held_mask))
