"""Expert driving data: tree-search episodes on the two-vehicle merge, and world-model windows.

``collect`` plays ``episodes`` episodes of ``baselines.tree_search`` driving vehicle_0 among
``n_vehicles - 1`` IDM/MOBIL drivers (paper: two vehicles), one ``.npz`` per episode written
atomically, so an interrupted run resumes where it stopped and a finished one is a no-op.
Episode k uses seed ``seed + k``; vehicle 1 starts on the ramp with probability
``ramp_vehicle`` (0.5: half the scenes are a merge interaction, half a highway one, so the
world model sees both kinds of neighbour it will be composed over), and vehicle_0 starts on a
random lane and speed (``randomize_ego``): the expert then wants to change lane or speed and
is sometimes blocked by the neighbour, the "do not move into that car" knowledge a
two-vehicle model needs once it is composed over a crowded road. A highway neighbour cruises
at a speed drawn from ``traffic_speed`` (15..30 m/s, where the evaluation traffic starts at
30 +- 1.5): with traffic at one speed the expert braked in 38 of 12,013 decisions, so the model
never learnt to brake behind the slowed cars that queue at the merge when N grows, and the
composed planner ran into them. With slow neighbours it still braked in only 23 of 8,411
decisions: with one other car on a two-lane road a lane change is always open, and merge-v0's
lane-change penalty is smaller than one step of its speed reward, so the tree search overtakes
every time. ``lane_change_cost`` (per lane change, in normalised reward) changes that: at 0.3
(``--lane-change-cost 0.3``) the expert braked in 167 and changed lane in 33 of the first 3,660
decisions (was 8 and 422), with no crash in 700 episodes. A world model trained on them (same
command and steps as the shipped one) did brake, but too late for a ramp car
merging at 17.5 m/s (an MDPVehicle cannot go below 20 m/s) and it no longer swerved: composed,
it crashed in 30% of ``benchmarks.driving``'s 20 episodes at N = 2 (shipped model: 10%) and 85%
at N = 4 (75%), so the shipped data keeps the default 0.
``keep_lane_frac`` (``--keep-lane-frac 0.5``) instead forbids lane changes in a seeded share of
the episodes (``TreeSearchConfig.keep_lane``), keeping the overtaking of the rest: the expert
braked in 301 of 4,219 such decisions, and a model trained on them brakes behind a slow car, but
composed it still changes lane into a car beside it (``benchmarks.driving_probe``; docs/driving_results.md), so
the shipped data keeps 0 here too.

Crashes: an episode where the expert crashed is kept on disk (``end = "crash"``) but, by
default, left out of the training windows - the world model imitates the expert's safe
behaviour, and a pre-crash trajectory is not a demonstration of it. ``include_crashes`` keeps
them (their future is padded by holding the crashed state).

A window at decision t of an episode, for each other vehicle k present at t:

- ``ego``     (7,)    raw features of vehicle_0 at t (absolute)
- ``other``   (7,)    raw features of vehicle k at t (absolute)
- ``future``  (H, 7)  vehicle_0 at t+1 .. t+H; past the episode end padded by constant-velocity
                       extrapolation (road end / horizon: the car drives on) or by holding (crash)
- ``action``  ()      the expert's meta-action at t (for checking the inverse planner)
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from baselines.tree_search import TreeSearchConfig, TreeSearchExpert
from dizco_envs.atomic_file import atomic_write, atomic_write_json
from dizco_envs import highway_merge_v0
from dizco_envs.highway.scenario import TARGET_SPEEDS, MergeConfig

EGO = "vehicle_0"
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class ExpertDataConfig:
    episodes: int = 100
    n_vehicles: int = 2                # paper: trained on two-vehicle interactions only
    ramp_vehicle: float = 0.5          # probability that vehicle 1 starts on the access ramp
    randomize_ego: bool = True         # vehicle_0 on a random lane / speed (scenario module doc)
    traffic_speed: tuple[float, float] = (15.0, 30.0)   # highway car's cruise speed (module doc)
    horizon: int = 40
    budget: int = 75                   # tree-search simulated steps per decision
    gamma: float = 0.7
    lane_change_cost: float = 0.0      # > 0: the expert follows a slower car rather than overtake (module doc)
    keep_lane_frac: float = 0.0        # share of episodes in which the expert may not change lanes (module doc)
    target_speeds: tuple[float, ...] = TARGET_SPEEDS   # the ego's FASTER / SLOWER grid (merge-v0: 20, 25, 30)
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"episodes must be a positive integer, got {self.episodes!r}")
        if self.n_vehicles < 2:
            raise ValueError(f"expert episodes need n_vehicles >= 2 (an ego and a neighbour), got {self.n_vehicles}")
        self.expert_config()                                            # validates budget, gamma, cost
        if not 0.0 <= self.keep_lane_frac <= 1.0:
            raise ValueError(f"keep_lane_frac must be in [0, 1], got {self.keep_lane_frac!r}")
        MergeConfig(target_speeds=self.target_speeds)                   # validates the speed grid

    def expert_config(self, keep_lane: bool = False) -> TreeSearchConfig:
        return TreeSearchConfig(budget=self.budget, gamma=self.gamma, lane_change_cost=self.lane_change_cost,
                                keep_lane=keep_lane)

    def keeps_lane(self, index: int) -> bool:
        """Whether episode ``index`` is a keep-lane one: a draw of its own seed, so a resumed or
        extended collection makes the same choice for it."""
        if self.keep_lane_frac <= 0.0:
            return False
        return bool(np.random.default_rng([self.seed + index, 7]).random() < self.keep_lane_frac)


def play_episode(cfg: ExpertDataConfig, index: int, expert: TreeSearchExpert | None = None) -> dict[str, np.ndarray]:
    """One expert episode: ``states`` (T+1, N, 7), ``actions`` (T,), ``rewards`` (T,), ``end``, ``seed``,
    ``keep_lane``. ``expert`` (reused across episodes) is ignored in a keep-lane episode."""
    env = highway_merge_v0.parallel_env(n_vehicles=cfg.n_vehicles, idm_vehicles="others",
                                        ramp_vehicle=cfg.ramp_vehicle, horizon=cfg.horizon,
                                        randomize_ego=cfg.randomize_ego, traffic_speed=cfg.traffic_speed,
                                        target_speeds=cfg.target_speeds)
    keep_lane = cfg.keeps_lane(index)
    if keep_lane or expert is None:
        expert = TreeSearchExpert(cfg.expert_config(keep_lane))
    expert.reset()
    seed = cfg.seed + index
    env.reset(seed=seed)
    states = [env.scenario.features(include_retired=True)]
    actions, rewards, end = [], [], "horizon"
    while env.agents:
        a = expert.act(env, EGO)
        _, r, terms, _, infos = env.step({EGO: a})
        actions.append(a)
        rewards.append(r[EGO])
        states.append(env.scenario.features(include_retired=True))
        if terms[EGO]:
            end = "crash" if infos[EGO]["crashed"] else "finish"
    return {"states": np.asarray(states, np.float32), "actions": np.asarray(actions, np.int64),
            "rewards": np.asarray(rewards, np.float32), "end": np.asarray(end), "seed": np.asarray(seed),
            "ramp_start": np.asarray(env.scenario.ramp_start), "keep_lane": np.asarray(keep_lane)}


def _episode_path(out: Path, k: int) -> Path:
    return out / "episodes" / f"ep_{k:05d}.npz"


def collect(out_dir: str | Path, cfg: ExpertDataConfig = ExpertDataConfig(), progress: bool = True) -> Path:
    """Write (or finish) ``cfg.episodes`` expert episodes under ``out_dir``; returns the folder.

    The manifest pins the config; resuming with a different one (other than more episodes)
    is an error rather than a silently mixed data set.
    """
    out = Path(out_dir)
    manifest = out / MANIFEST
    want = {k: v for k, v in json.loads(json.dumps(asdict(cfg))).items() if k != "episodes"}   # tuples as lists
    if manifest.exists():
        have = json.loads(manifest.read_text())
        old = {k: v for k, v in have.get("config", {}).items() if k != "episodes"}
        old.setdefault("traffic_speed", list(MergeConfig.traffic_speed))   # data made before the fields existed
        old.setdefault("lane_change_cost", 0.0)
        old.setdefault("target_speeds", list(TARGET_SPEEDS))
        old.setdefault("keep_lane_frac", 0.0)
        if old != want:
            raise ValueError(f"{out} holds expert data made with {old}, not {want}; use another folder")
    atomic_write_json(manifest, {"config": asdict(cfg),
                                 "format": "one npz per episode (see dizco_agent.driving.dataset)"})
    todo = [k for k in range(cfg.episodes) if not _episode_path(out, k).exists()]
    from tqdm import tqdm
    bar = tqdm(total=cfg.episodes, initial=cfg.episodes - len(todo), desc="expert episodes", disable=not progress)
    expert = TreeSearchExpert(cfg.expert_config())
    for k in todo:
        ep = play_episode(cfg, k, expert)
        atomic_write(_episode_path(out, k), lambda p: _save_npz(p, ep))
        bar.update(1)
        bar.set_postfix(end=str(ep["end"]), steps=len(ep["actions"]))
    bar.close()
    return out


def _save_npz(path: str, ep: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as f:
        np.savez_compressed(f, **ep)


def load_episodes(data_dir: str | Path) -> list[dict[str, np.ndarray]]:
    files = sorted((Path(data_dir) / "episodes").glob("ep_*.npz"))
    if not files:
        raise FileNotFoundError(f"no expert episodes under {data_dir} (run: python -m dizco_agent.driving.dataset)")
    out = []
    for f in files:
        with np.load(f) as z:
            out.append({k: z[k] for k in z.files})
    return out


def _future(ego_track: np.ndarray, t: int, horizon: int, crashed: bool) -> np.ndarray:
    """ego rows t+1 .. t+H of a (T+1, 7) track, padded past its end (see the module docstring)."""
    T = len(ego_track) - 1
    rows = list(ego_track[t + 1: t + 1 + horizon])
    last = ego_track[T].copy()
    while len(rows) < horizon:
        if not crashed:
            last = last.copy()
            last[1:3] += last[3:5]       # 1 s at constant velocity
        rows.append(last)
    return np.asarray(rows, np.float32)


class DrivingWindows:
    """Every (decision, neighbour) window of a set of episodes, as stacked arrays (see module doc)."""

    def __init__(self, episodes: Sequence[dict[str, np.ndarray]], horizon: int = 8, include_crashes: bool = False):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        ego, other, future, action = [], [], [], []
        self.skipped_crashes = 0
        for ep in episodes:
            crashed = str(ep["end"]) == "crash"
            if crashed and not include_crashes:
                self.skipped_crashes += 1
                continue
            states, acts = ep["states"], ep["actions"]
            for t in range(len(acts)):
                fut = _future(states[:, 0], t, horizon, crashed)
                for k in range(1, states.shape[1]):
                    if states[t, k, 0] > 0.5:
                        ego.append(states[t, 0])
                        other.append(states[t, k])
                        future.append(fut)
                        action.append(acts[t])
        if not ego:
            raise ValueError("no windows: every episode was a crash (include_crashes=True keeps them) or empty")
        self.arrays = {"ego": np.asarray(ego, np.float32), "other": np.asarray(other, np.float32),
                       "future": np.asarray(future, np.float32), "action": np.asarray(action, np.int64)}
        self.horizon = horizon

    def __len__(self) -> int:
        return len(self.arrays["ego"])

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        return {k: v[i] for k, v in self.arrays.items()}

    def get_batch(self, indices: np.ndarray) -> dict[str, np.ndarray]:
        return {k: v[indices] for k, v in self.arrays.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dizco_agent.driving.dataset",
                                description="Collect tree-search expert episodes on the merge (resumable).")
    d = ExpertDataConfig()
    p.add_argument("--out", required=True, help="output folder (manifest.json + episodes/ep_XXXXX.npz)")
    p.add_argument("--episodes", type=int, default=d.episodes)
    p.add_argument("--n-vehicles", type=int, default=d.n_vehicles)
    p.add_argument("--ramp-vehicle", type=float, default=d.ramp_vehicle)
    p.add_argument("--fixed-ego", action="store_true", help="vehicle_0 always at merge-v0's start")
    p.add_argument("--traffic-speed", type=float, nargs=2, default=list(d.traffic_speed), metavar=("LOW", "HIGH"),
                   help="m/s range of the highway car's cruise speed")
    p.add_argument("--horizon", type=int, default=d.horizon)
    p.add_argument("--budget", type=int, default=d.budget)
    p.add_argument("--gamma", type=float, default=d.gamma)
    p.add_argument("--lane-change-cost", type=float, default=d.lane_change_cost)
    p.add_argument("--keep-lane-frac", type=float, default=d.keep_lane_frac,
                   help="share of episodes in which the expert may not change lanes (it brakes behind slower cars)")
    p.add_argument("--target-speeds", type=float, nargs="+", default=list(d.target_speeds), metavar="V",
                   help="m/s grid of the expert's FASTER / SLOWER (merge-v0: 20 25 30)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    try:
        cfg = ExpertDataConfig(episodes=a.episodes, n_vehicles=a.n_vehicles, ramp_vehicle=a.ramp_vehicle,
                               randomize_ego=not a.fixed_ego, traffic_speed=tuple(a.traffic_speed),
                               horizon=a.horizon, budget=a.budget,
                               gamma=a.gamma, lane_change_cost=a.lane_change_cost, keep_lane_frac=a.keep_lane_frac,
                               target_speeds=tuple(a.target_speeds), seed=a.seed)
        out = collect(a.out, cfg, progress=not a.no_progress)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    eps = load_episodes(out)
    ends = [str(e["end"]) for e in eps]
    print(f"{len(eps)} episodes in {out}: " + ", ".join(f"{k} {ends.count(k)}" for k in sorted(set(ends))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
