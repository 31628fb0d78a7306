"""The inverse planner's safety filter (our addition, not the paper's): which meta-actions may be played.

A one-step check of the ego's own exactly known motion (``simulate_alone``) against a myopic model
of the other cars. Two longitudinal rules, one lateral one, chosen by a ``SafetyRule``:

- time to collision (``ttc`` s): at the end of the action's 1 s, every car of the ego's lane,
  ahead or behind, extrapolated at constant velocity, is at least ``ttc`` seconds from
  closing the bumper gap;
- braking room (``brake_gap`` m > 0; replaces the time-to-collision rule for the cars ahead): the
  ego could still brake behind each car ahead of it - its path of the action followed by
  ``BRAKE_DECISIONS`` SLOWER decisions keeps a bumper gap of ``brake_gap`` metres to the car,
  extrapolated at its current velocity and, where given, its current deceleration (until it
  stops). A car 1.5 m/s slower 40 m ahead fails a 4 s time to collision only once within 6 m,
  but a car braking hard fails it late; the braking rule asks the question a driver asks (can I
  still stop behind it?) and lets the ego follow at speed where that is safe;
- the swept path (always on): the action's whole 1 s path, frame by frame, never comes beside
  another car within ``SWEEP_MARGIN`` (a lane change cut across a car in the target lane, which
  a check of the end point alone misses).

Another vehicle changing lanes is taken to occupy both lanes, its lateral position now and 1 s
later: highway-env's drivers abort a lane change when it conflicts, so the lane a car is leaving
is not yet free. A car on the access ramp is taken to be in the right lane as well, where the
ramp ends (it must merge; seen only as a car beside, it was closed on at 10 m/s until it cut in).
When no action passes, the ones with the largest time to collision (then the largest gap) are
allowed: braking, usually.

``strict_lane_change`` (with the braking rule; off by default) asks more of a lane change than of
keeping the lane: it must keep the time-to-collision margin to the cars ahead in its target lane
too, not only braking room, and when no action passes only the keep-lane actions are fallbacks.
Why: with the braking rule alone, the crashes traced on the tuning seeds were lane changes,
taken after braking, into the other lane's slow cars - a car that changes lanes cannot brake
behind a car it is still cutting in on.

Shapes: a vehicle row is the 7 raw features (presence, x, y, vx, vy, cos_h, sin_h; absolute, m and
m/s); ``others`` (K, 7); a path (F, 7), one row per simulation frame (15 per decision).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DECISION_S = 1.0                   # one meta-action lasts 1 s (policy frequency 1 Hz)
LANE_HALF_WIDTH = 2.0              # m: StraightLane.DEFAULT_WIDTH / 2; closer in y = the same lane
VEHICLE_LENGTH = 5.0               # m: Vehicle.LENGTH, bumper-to-bumper gap = centre distance - length
VEHICLE_WIDTH = 2.0                # m: Vehicle.WIDTH; closer than this laterally = side by side
RAMP_Y = 6.0                       # m: y beyond the right lane (centre 4) = on the access ramp, which
RIGHT_LANE_Y = 4.0                 #    ends in the right lane: a car there is about to be in it
SWEEP_MARGIN = (1.0, 0.5)          # m (along, across): slack of the swept check for the others' own moves
SLOWER = 4                         # DiscreteMetaAction's SLOWER
LANE_CHANGES = (0, 2)              # DiscreteMetaAction's LANE_LEFT, LANE_RIGHT
BRAKE_DECISIONS = 3                # SLOWER steps after the action: 30 -> 15 m/s on a 5 m/s grid


@dataclass(frozen=True)
class SafetyRule:
    """Which filter the inverse planner applies (module docstring); the default is none, the paper's
    planner. ``DrivingPlannerConfig.safety_rule`` builds it from the planner's flags."""

    ttc: float = 0.0                   # s; > 0: the time-to-collision rule (0: no filter)
    brake_gap: float = 0.0             # m; > 0: braking room for the cars ahead instead
    strict_lane_change: bool = False   # with the braking rule: lane changes keep the margin ahead too

    def __post_init__(self):
        if self.ttc < 0:
            raise ValueError(f"safety rule: ttc must be >= 0 seconds, got {self.ttc}")
        if self.brake_gap < 0:
            raise ValueError(f"safety rule: brake_gap must be >= 0 metres, got {self.brake_gap}")
        if self.brake_gap > 0 and self.ttc <= 0:
            raise ValueError("safety rule: brake_gap needs ttc > 0 (the time-to-collision rule still checks "
                             f"the cars behind), got ttc={self.ttc}")
        if self.strict_lane_change and self.brake_gap <= 0:
            raise ValueError("safety rule: strict_lane_change needs brake_gap > 0 (without the braking rule "
                             "every action already keeps the time-to-collision margin)")

    @property
    def on(self) -> bool:
        return self.ttc > 0


def time_to_collision(ego: np.ndarray, others: np.ndarray, same_lane: np.ndarray) -> tuple[float, float]:
    """(time to collision s, smallest bumper gap m) of the ego (7 raw features) with the vehicles of
    ``others`` (K, 7) marked ``same_lane`` (K,), ahead or behind, at their current velocities.
    The time is inf when none closes and 0 when one already overlaps (the gap is then <= 0, the
    deeper the overlap the smaller: a tie-break between actions that are all unsafe)."""
    ttc, min_gap = np.inf, np.inf
    for o, lane in zip(others, same_lane):
        if o[0] < 0.5 or not lane:
            continue
        dx = o[1] - ego[1]
        gap = abs(dx) - VEHICLE_LENGTH
        min_gap = min(min_gap, gap)
        closing = (ego[3] - o[3]) if dx > 0 else (o[3] - ego[3])
        if gap <= 0:
            ttc = 0.0
        elif closing > 1e-6:
            ttc = min(ttc, gap / closing)
    return ttc, min_gap


def swept_overlap(path: np.ndarray, others: np.ndarray, margin: tuple[float, float] = SWEEP_MARGIN) -> float:
    """The smallest bumper gap (m, negative = overlap) along the ego's 1 s ``path`` (F, 7) to every
    vehicle of ``others`` (K, 7) extrapolated at constant velocity, counting only the frames where
    the two are side by side laterally (closer than a car width plus ``margin[1]``); inf when they
    never are."""
    now = np.asarray(others, np.float64).reshape(-1, 7)
    now = now[now[:, 0] > 0.5]
    if not len(now) or path.ndim != 2:
        return np.inf
    tau = (np.arange(1, len(path) + 1) / len(path) * DECISION_S)[:, None]       # (F, 1)
    ox = now[None, :, 1] + now[None, :, 3] * tau                                # (F, K)
    oy = now[None, :, 2] + now[None, :, 4] * tau
    beside = np.abs(oy - path[:, None, 2]) < VEHICLE_WIDTH + margin[1]
    gap = np.abs(ox - path[:, None, 1]) - VEHICLE_LENGTH - margin[0]
    return float(gap[beside].min()) if beside.any() else np.inf


def extrapolate_x(others: np.ndarray, tau: np.ndarray, decel: np.ndarray | None = None) -> np.ndarray:
    """(T, K) longitudinal positions of ``others`` (K, 7) after ``tau`` (T,) seconds at their current
    velocity, or slowing at ``decel`` (K,) m/s^2 (<= 0) until they stop."""
    x, v = others[:, 1][None], others[:, 3][None]
    a = np.zeros_like(v) if decel is None else np.minimum(np.asarray(decel, np.float64)[None], 0.0)
    t_stop = np.where(a < 0, -v / np.where(a < 0, a, -1.0), np.inf)                 # (1, K)
    t = np.minimum(np.asarray(tau, np.float64)[:, None], np.maximum(t_stop, 0.0))   # (T, K)
    return x + v * t + 0.5 * a * t ** 2


def braking_gap(path: np.ndarray, others: np.ndarray, lanes: np.ndarray, decel: np.ndarray | None = None) -> float:
    """The smallest bumper gap (m, negative = overlap) along the ego's braking ``path`` (P, 7) - one
    row per frame, its first frame 1/15 s from now - to every car of ``others`` (K, 7) ahead of it
    now, counted at the frames where the ego is in one of that car's ``lanes`` (L, K) (lateral
    positions it is taken to occupy); inf when there is none."""
    frames = len(path)
    per_decision = frames // (1 + BRAKE_DECISIONS)
    tau = np.arange(1, frames + 1) / per_decision * DECISION_S
    ox = extrapolate_x(others, tau, decel)                                          # (P, K)
    ego_x_now = path[0, 1] - path[0, 3] * DECISION_S / per_decision                 # one frame back
    ahead = (others[:, 1] > ego_x_now) & (others[:, 0] > 0.5)                       # (K,)
    in_lane = (np.abs(path[:, None, None, 2] - lanes[None]) < LANE_HALF_WIDTH).any(axis=1)   # (P, K)
    gap = ox - path[:, None, 1] - VEHICLE_LENGTH
    mask = in_lane & ahead[None]
    return float(gap[mask].min()) if mask.any() else np.inf


def safe_actions(outcomes: dict[int, np.ndarray], others: np.ndarray, rule: SafetyRule,
                 braking: dict[int, np.ndarray] | None = None, decel: np.ndarray | None = None) -> list[int]:
    """The actions whose outcome passes the filter ``rule`` (module docstring; ``rule.ttc`` > 0)
    with respect to ``others`` (K, 7); if none does, the ones with the largest time to collision
    (then the largest gap).

    ``outcomes[a]`` is the ego's features after the action (7,), or its whole 1 s path (F, 7): then
    the swept check applies too. With ``rule.brake_gap > 0``, ``braking[a]`` is the path of the
    action followed by ``BRAKE_DECISIONS`` SLOWER decisions (``braking_paths``) and ``decel`` (K,)
    the others' current deceleration (None: constant velocity); cars ahead are then checked for
    braking room instead of time to collision, except, with ``rule.strict_lane_change``, by a lane
    change, which must pass both; its fallbacks are then the keep-lane actions."""
    now = np.asarray(others, np.float64).reshape(-1, 7)
    later = now.copy()
    later[:, 1:3] += later[:, 3:5] * DECISION_S
    merging = np.where(now[:, 2] > RAMP_Y, RIGHT_LANE_Y, now[:, 2])
    lanes = np.stack([now[:, 2], later[:, 2], merging])                             # (3, K)
    if rule.brake_gap > 0 and braking is None:
        raise ValueError("brake_gap > 0 needs the braking paths of the actions (braking_paths)")
    score, passed = {}, []
    for a, path in outcomes.items():
        path = np.asarray(path, np.float64)
        out = path[-1] if path.ndim == 2 else path
        same_lane = (np.abs(out[2] - lanes) < LANE_HALF_WIDTH).any(axis=0)
        if rule.brake_gap > 0 and not (rule.strict_lane_change and a in LANE_CHANGES):
            same_lane &= later[:, 1] < out[1]              # the cars ahead get the braking rule
        t, gap = time_to_collision(out, later, same_lane)
        ok = t >= rule.ttc
        swept = swept_overlap(path, now)
        if swept <= 0:
            t, gap, ok = 0.0, min(gap, swept), False
        if rule.brake_gap > 0:
            room = braking_gap(np.asarray(braking[a], np.float64), now, lanes, decel)
            if room < rule.brake_gap:
                t, gap, ok = 0.0, min(gap, room), False
        score[a] = (t, gap)
        if ok:
            passed.append(a)
    if passed:
        return sorted(passed)
    if rule.strict_lane_change:                            # brake in the lane rather than swerve
        score = {a: t for a, t in score.items() if a not in LANE_CHANGES} or score
    top = max(score.values())
    return sorted(a for a, t in score.items() if t == top)


def braking_paths(vehicle, actions: list[int]) -> dict[int, np.ndarray]:
    """Each action's path followed by ``BRAKE_DECISIONS`` SLOWER decisions, (15 * (1 + B), 7), of the
    ego's own controller alone: what braking at once after the action would do."""
    from dizco_envs.highway.scenario import simulate_alone
    return {a: np.concatenate(simulate_alone(vehicle, [a] + [SLOWER] * BRAKE_DECISIONS, every_frame=True))
            for a in sorted(actions)}
