"""highway-env's merge road with N vehicles of chosen drivers: the simulator under ``highway_merge_v0``.

``MergeScenario`` subclasses highway-env's ``MergeEnv`` and keeps its road (merge-v0 geometry: a
two-lane highway, an access ramp joining at x = 230..310 m, an obstacle at the ramp's end), its
reward constants, its 15 Hz simulation and its 1 Hz meta-action decisions. What it changes is
who is on the road: merge-v0 always has one MDPVehicle ego plus four IDM cars; here there are
``n_vehicles`` vehicles, each driven either by the caller (an ``MDPVehicle`` taking the five
discrete meta-actions) or by highway-env's own IDM/MOBIL driver (``IDMVehicle``).

Scene layout (deterministic given the seed):

- vehicle 0 starts where merge-v0's ego does: highway lane 1 at x = 30 m, 30 m/s; with
  ``randomize_ego`` on a random highway lane at x = 30 +- 10 m, 20..30 m/s instead (training
  data: a car that wants to change lane or speed and is sometimes blocked teaches a
  two-vehicle model when NOT to move, which is what composing it over N vehicles needs);
- with ``ramp_vehicle`` (a probability; True = 1) vehicle 1 starts on the access ramp at
  x ~ 110 +- 20 m, ~20 m/s (merge-v0's merging car, jittered so that episodes differ);
- every other vehicle starts on a random highway lane at x in [0, 180] m, at least 15 m from
  any vehicle of its lane (merge-generic-v0's spawn rule), at a speed drawn from ``traffic_speed``
  (default 30 +- 1.5 m/s; the training data widens it to slow drivers, see
  ``dizco_agent.driving.dataset``), which IDM keeps as its cruise speed.

Everything is computed per vehicle, so any vehicle can be an agent: ``features`` (the raw
Kinematics 7-tuple), ``observe`` (highway-env's normalised Kinematics observation, rebuilt in
numpy - the pandas original costs ~3.5 ms, a quarter of a simulation step) and
``merge_reward`` (MergeEnv's reward with the vehicle in the ego's place). The episode rules
(who terminates when) live in the PettingZoo env.

Shape glossary (N = n_vehicles, V = observed_vehicles, F = 7 features):

- features   (N, F) float  presence, x, y, vx, vy, cos_h, sin_h; absolute, metres and m/s;
                           a vehicle that left the road has an all-zero row
- observe    (V, F) float  row 0 the observer (absolute), then the V - 1 nearest objects ahead
                           (vehicles and the ramp-end obstacle) relative to it, scaled to [-1, 1]
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Mapping, Sequence

import gymnasium as gym
import numpy as np
from highway_env import utils
from highway_env.envs.merge_env import MergeEnv
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

FEATURES = ("presence", "x", "y", "vx", "vy", "cos_h", "sin_h")
ACTIONS = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")   # DiscreteMetaAction.ACTIONS_ALL
IDLE = 1
MAX_VEHICLES = 10
END_X = 370.0                     # merge-v0 terminates once the ego has passed the access ramp
PERCEPTION_DISTANCE = 5.0 * Vehicle.MAX_SPEED   # AbstractEnv.PERCEPTION_DISTANCE (200 m)
# KinematicObservation's default ranges on this road (2 highway lanes of 4 m): x, y, vx, vy.
OBS_SCALE = np.array([1.0, 5.0 * Vehicle.MAX_SPEED, 2 * 4.0, 2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED, 1.0, 1.0])
OBS_SCALED = np.array([False, True, True, True, True, False, False])

EGO_LANE, EGO_X, EGO_SPEED = ("a", "b", 1), 30.0, 30.0
RAMP_LANE, RAMP_X, RAMP_SPEED = ("j", "k", 0), 110.0, 20.0
TARGET_SPEEDS = tuple(float(v) for v in MDPVehicle.DEFAULT_TARGET_SPEEDS)   # merge-v0: 20, 25, 30 m/s
HIGHWAY_SPAWN, SPAWN_GAP, SPAWN_TRIES = (0.0, 180.0), 15.0, 200


def _indices(value, n: int, name: str) -> tuple[int, ...]:
    """``"none"``, ``"others"`` (all but vehicle 0), ``"all"`` or explicit vehicle indices."""
    if isinstance(value, str):
        table = {"none": (), "others": tuple(range(1, n)), "all": tuple(range(n))}
        if value not in table:
            raise ValueError(f"{name} must be 'none', 'others', 'all' or vehicle indices, got {value!r}")
        return table[value]
    try:
        idx = tuple(int(i) for i in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 'none', 'others', 'all' or vehicle indices, got {value!r}") from None
    bad = [i for i in idx if not 0 <= i < n]
    if bad:
        raise ValueError(f"{name}: vehicle indices {bad} out of range for n_vehicles={n} (valid 0..{n - 1})")
    if len(set(idx)) != len(idx):
        raise ValueError(f"{name}: repeated vehicle indices in {list(idx)}")
    return tuple(sorted(idx))


@dataclass(frozen=True)
class MergeConfig:
    """Who is on the merge road and how long an episode lasts; validated on construction.

    ``idm_vehicles`` are traffic driven by highway-env's IDM/MOBIL and are not agents (the
    paper's setting: one planned ego among N - 1 such drivers is ``idm_vehicles="others"``).
    ``idm_agents`` are agents whose vehicle IDM/MOBIL drives anyway: they observe and are
    rewarded like any agent but their actions are ignored, which scores highway-env's own
    driver with the same metrics as a learned one.
    """

    n_vehicles: int = 2
    idm_vehicles: tuple[int, ...] | str = ()
    idm_agents: tuple[int, ...] | str = ()
    ramp_vehicle: float | bool = True        # probability that vehicle 1 starts on the ramp
    horizon: int = 40                        # decisions (s) before truncation; ~12 needed at 30 m/s
    observed_vehicles: int = 5               # Kinematics rows (highway-env's default)
    randomize_ego: bool = False              # vehicle 0 on a random lane / speed (see module doc)
    traffic_speed: tuple[float, float] = (28.5, 31.5)   # m/s range of the highway cars' start (= cruise) speed
    # The speeds FASTER / SLOWER step between for caller-driven vehicles (MDPVehicle.target_speeds).
    # merge-v0's (20, 25, 30) cannot brake below 20 m/s, which a car behind a slow merging one needs.
    target_speeds: tuple[float, ...] = TARGET_SPEEDS

    def __post_init__(self):
        n = self.n_vehicles
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_VEHICLES:
            raise ValueError(f"n_vehicles must be an integer in 1..{MAX_VEHICLES}, got {n!r}")
        object.__setattr__(self, "n_vehicles", int(n))
        idm = _indices(self.idm_vehicles, n, "idm_vehicles")
        auto = _indices(self.idm_agents, n, "idm_agents")
        if set(idm) & set(auto):
            raise ValueError(f"vehicles {sorted(set(idm) & set(auto))} are in both idm_vehicles and idm_agents")
        if len(idm) == n:
            raise ValueError("every vehicle is IDM traffic: at least one vehicle must be an agent "
                             "(use idm_agents to score highway-env's driver as an agent)")
        object.__setattr__(self, "idm_vehicles", idm)
        object.__setattr__(self, "idm_agents", auto)
        p = float(self.ramp_vehicle) if isinstance(self.ramp_vehicle, (bool, int, float, np.floating)) else None
        if p is None or not 0.0 <= p <= 1.0:
            raise ValueError(f"ramp_vehicle must be a bool or a probability in [0, 1], got {self.ramp_vehicle!r}")
        if p > 0 and n < 2:
            raise ValueError("ramp_vehicle needs n_vehicles >= 2 (vehicle 1 is the merging car); "
                             "pass ramp_vehicle=False for a lone ego")
        object.__setattr__(self, "ramp_vehicle", p)
        if not isinstance(self.randomize_ego, (bool, np.bool_)):
            raise ValueError(f"randomize_ego must be a bool, got {self.randomize_ego!r}")
        speeds = tuple(float(v) for v in self.traffic_speed) if np.ndim(self.traffic_speed) == 1 else ()
        if len(speeds) != 2 or not 0.0 < speeds[0] <= speeds[1] <= 40.0:
            raise ValueError("traffic_speed must be (low, high) m/s with 0 < low <= high <= 40, "
                             f"got {self.traffic_speed!r}")
        object.__setattr__(self, "traffic_speed", speeds)
        grid = tuple(float(v) for v in self.target_speeds) if np.ndim(self.target_speeds) == 1 else ()
        if len(grid) < 2 or any(b <= a for a, b in zip(grid, grid[1:])) or not 0.0 <= grid[0] or grid[-1] > 40.0:
            raise ValueError(f"target_speeds must be >= 2 increasing speeds in 0..40 m/s, got {self.target_speeds!r}")
        object.__setattr__(self, "target_speeds", grid)
        for name, lo in (("horizon", 1), ("observed_vehicles", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
            object.__setattr__(self, name, int(v))

    @property
    def agent_ids(self) -> tuple[int, ...]:
        """Vehicles that are PettingZoo agents (everything but IDM traffic), in index order."""
        return tuple(i for i in range(self.n_vehicles) if i not in self.idm_vehicles)


class MergeScenario(MergeEnv):
    """The merge road with ``cfg.n_vehicles`` vehicles; ``fleet[i]`` is vehicle i for the whole episode."""

    def __init__(self, cfg: MergeConfig, render_mode: str | None = None):
        self.cfg = cfg
        self.fleet: list[Vehicle] = []
        self.ramp_start = False
        super().__init__(config={"simulation_frequency": 15, "policy_frequency": 1}, render_mode=render_mode)

    # -- scene --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Seed, rebuild road and vehicles. Skips AbstractEnv.reset's pandas observation (unused here)."""
        gym.Env.reset(self, seed=seed)
        self.update_metadata()
        self.time = self.steps = 0
        self.done = False
        self._reset()
        return None, {}

    def _make_vehicles(self) -> None:
        cfg, road, rng = self.cfg, self.road, self.np_random
        drivers = ["idm" if i in cfg.idm_vehicles or i in cfg.idm_agents else "agent" for i in range(cfg.n_vehicles)]

        def make(i: int, lane_index, x: float, speed: float) -> Vehicle:
            position = road.network.get_lane(lane_index).position(x, 0.0)
            if drivers[i] == "idm":
                return IDMVehicle(road, position, speed=speed)
            return MDPVehicle(road, position, speed=speed, target_speeds=np.array(cfg.target_speeds))

        # Always draw the same numbers in the same order, so a seed fixes the scene (and
        # switching randomize_ego moves other cars only where the 15 m spawn rule now differs).
        ego_lane, ego_dx, ego_speed = int(rng.integers(2)), rng.uniform(-10.0, 10.0), rng.uniform(20.0, 30.0)
        if cfg.randomize_ego:
            lane_index, x0, v0 = ("a", "b", ego_lane), EGO_X + ego_dx, ego_speed
        else:
            lane_index, x0, v0 = EGO_LANE, EGO_X, EGO_SPEED
        fleet = [make(0, lane_index, x0, v0)]
        spawned: dict[int, list[float]] = {0: [], 1: []}
        spawned[lane_index[2]].append(x0)
        ramp_draw = rng.random()
        ramp_x, ramp_speed = RAMP_X + rng.uniform(-20.0, 20.0), RAMP_SPEED + rng.uniform(-2.0, 2.0)
        self.ramp_start = cfg.n_vehicles >= 2 and ramp_draw < cfg.ramp_vehicle
        if self.ramp_start:
            merging = make(1, RAMP_LANE, ramp_x, ramp_speed)
            if isinstance(merging, IDMVehicle):
                merging.target_speed = 30.0      # merge-v0: the merging car wants highway speed
            fleet.append(merging)
        for i in range(len(fleet), cfg.n_vehicles):
            for _ in range(SPAWN_TRIES):
                lane = int(rng.integers(2))
                x = float(rng.uniform(*HIGHWAY_SPAWN))
                # IDM cruises at its start speed (ControlledVehicle's target_speed default)
                speed = float(rng.uniform(*cfg.traffic_speed))
                if all(abs(x - p) > SPAWN_GAP for p in spawned[lane]):
                    spawned[lane].append(x)
                    fleet.append(make(i, ("a", "b", lane), x, speed))
                    break
            else:   # cannot happen below MAX_VEHICLES (24 free slots), but never loop forever
                raise RuntimeError(f"could not place vehicle {i} {SPAWN_GAP} m from the others")
        road.vehicles = list(fleet)
        self.fleet = fleet
        agents = [fleet[i] for i in cfg.agent_ids]
        self.controlled_vehicles = agents or [fleet[0]]   # highway-env renders around the first

    def clone(self) -> "MergeScenario":
        """A deep copy for look-ahead (tree search); the static road network is shared, not copied."""
        return copy.deepcopy(self, {id(self.road.network): self.road.network})

    def on_road(self, i: int) -> bool:
        return any(v is self.fleet[i] for v in self.road.vehicles)

    def retire(self, i: int) -> None:
        """Take vehicle i off the road (it drove past the end): it no longer moves or collides."""
        self.road.vehicles = [v for v in self.road.vehicles if v is not self.fleet[i]]

    # -- dynamics -----------------------------------------------------------------------------
    def step_joint(self, actions: Mapping[int, int]) -> None:
        """One decision (1 s = 15 frames): ``actions[i]`` for each caller-driven vehicle i."""
        frames = int(self.config["simulation_frequency"] // self.config["policy_frequency"])
        dt = 1 / self.config["simulation_frequency"]
        for frame in range(frames):
            if frame == 0:
                for i, a in actions.items():
                    self.fleet[i].act(ACTIONS[a])
            self.road.act()
            self.road.step(dt)
            self.steps += 1
            if frame < frames - 1:
                self._automatic_rendering()
        self.time += 1 / self.config["policy_frequency"]

    def available_actions(self, i: int) -> list[int]:
        """DiscreteMetaAction.get_available_actions for vehicle i: no lane change off the road,
        no FASTER / SLOWER beyond the target-speed grid."""
        v = self.fleet[i]
        actions = [IDLE]
        network = self.road.network
        for l_index in network.side_lanes(v.lane_index):
            if network.get_lane(l_index).is_reachable_from(v.position):
                if l_index[2] < v.lane_index[2]:
                    actions.append(0)
                if l_index[2] > v.lane_index[2]:
                    actions.append(2)
        if isinstance(v, MDPVehicle):
            if v.speed_index < v.target_speeds.size - 1:
                actions.append(3)
            if v.speed_index > 0:
                actions.append(4)
        return sorted(set(actions))

    # -- what vehicles see and get ------------------------------------------------------------
    def features(self, include_retired: bool = False) -> np.ndarray:
        """(N, 7) raw absolute Kinematics features of every vehicle.

        A vehicle that left the road has an all-zero row, unless ``include_retired`` (then its
        last state, presence 1: what a recorded trajectory wants at the end of an episode).
        """
        out = np.zeros((len(self.fleet), len(FEATURES)), np.float64)
        on = {id(v) for v in self.road.vehicles}
        for i, v in enumerate(self.fleet):
            if include_retired or id(v) in on:
                out[i] = _raw(v)
        return out

    def observe(self, i: int) -> np.ndarray:
        """highway-env's Kinematics observation (sorted, normalised, clipped, see_behind=False) of vehicle i."""
        v, count = self.fleet[i], self.cfg.observed_vehicles
        rows = np.zeros((count, len(FEATURES)))
        rows[0] = _raw(v)
        near = self.road.close_objects_to(v, PERCEPTION_DISTANCE, count=count - 1, see_behind=False,
                                          sort=True) if count > 1 else []
        for k, o in enumerate(near, start=1):
            rows[k] = _raw(o)
            rows[k, 1:5] -= rows[0, 1:5]
        scaled = rows / OBS_SCALE
        scaled[:, OBS_SCALED] = np.clip(scaled[:, OBS_SCALED], -1, 1)
        return scaled.astype(np.float32)

    def merging_penalty(self) -> float:
        """MergeEnv's altruistic term: relative speed deficit of the cars on the ramp's merge section."""
        return sum((v.target_speed - v.speed) / v.target_speed for v in self.road.vehicles
                   if v.lane_index == ("b", "c", 2) and isinstance(v, ControlledVehicle))

    def merge_reward(self, i: int, action: int | None, merging: float | None = None) -> tuple[float, dict]:
        """MergeEnv._reward with vehicle i as the ego (``action`` None: no lane-change penalty).

        Like highway-env the value is the lmap of the weighted sum to [0, 1] without clipping
        (a car above 30 m/s or on the ramp lane can exceed 1).
        """
        c, v = self.config, self.fleet[i]
        parts = {
            "collision_reward": float(v.crashed),
            "right_lane_reward": v.lane_index[2] / 1,
            "high_speed_reward": utils.lmap(v.speed, c["reward_speed_range"], [0, 1]),
            "lane_change_reward": float(action in (0, 2)),
            "merging_speed_reward": self.merging_penalty() if merging is None else merging,
        }
        total = sum(c.get(name, 0) * value for name, value in parts.items())
        lo = c["collision_reward"] + c["merging_speed_reward"]
        hi = c["high_speed_reward"] + c["right_lane_reward"]
        return float(utils.lmap(total, [lo, hi], [0, 1])), parts

    def finished(self, i: int) -> bool:
        return bool(self.fleet[i].position[0] > END_X)


def _raw(o) -> np.ndarray:
    """The 7 features of a road object (vehicle or obstacle), absolute."""
    (x, y), (vx, vy), (c, s) = o.position, o.velocity, o.direction
    return np.array([1.0, x, y, vx, vy, c, s])


def simulate_alone(vehicle: MDPVehicle, actions: Sequence[int], frequency: int = 15,
                   every_frame: bool = False) -> list[np.ndarray]:
    """Features of a copy of ``vehicle`` after each of ``actions`` (1 s each) on an otherwise empty road;
    with ``every_frame`` a (frequency, 7) array per action, one row after each simulation frame.

    An MDPVehicle's controller never looks at other cars, so this is its exact motion unless it
    collides: the known ego dynamics that the inverse planner inverts. The copy shares the
    (static) road network and nothing mutable with the original.
    """
    from highway_env.road.road import Road
    road = Road(network=vehicle.road.network, vehicles=[], np_random=np.random.default_rng(0))
    twin = copy.copy(vehicle)
    twin.road, twin.position, twin.action = road, vehicle.position.copy(), dict(vehicle.action)
    twin.route = list(vehicle.route) if vehicle.route else vehicle.route
    twin.crashed, twin.impact = False, None
    road.vehicles.append(twin)
    out = []
    for a in actions:
        frames = []
        for frame in range(frequency):
            if frame == 0:
                twin.act(ACTIONS[a])
            twin.act()
            twin.step(1 / frequency)
            if every_frame:
                frames.append(_raw(twin))
        out.append(np.asarray(frames) if every_frame else _raw(twin))
    return out
