"""People moving over time: heights, activities, trajectories inside a region, articulated poses.

Each person has a height, a build, a cadence and a style; they switch between standing, walking
and running in bouts, turn smoothly (a random turning rate plus steering away from the region's
edge and from other people), and their joints follow :func:`~.body.gait_angles`. Positions are
integrated at no less than ``sim_hz`` and sampled at the scene's frame rate.

World frame: metres, z up, the ground at z = 0, the region centred on the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..skeleton import Skeleton, get_skeleton
from .body import articulate, gait_angles, place_on_ground, rest_pose

__all__ = ["MotionParams", "PeopleMotion", "simulate_people", "initial_positions"]

_ACTIVITIES = ("idle", "walk", "run")


def _check_range(name: str, value: tuple[float, float], low: float = 0.0) -> None:
    if len(value) != 2 or not (low <= value[0] <= value[1]) or not all(map(math.isfinite, value)):
        raise ValueError(f"{name} must be (low, high) with {low} <= low <= high; got {value}")


@dataclass(frozen=True)
class MotionParams:
    """How many people there are and how they move.

    Attributes
    ----------
    people : int
        Number of people P (all present in every frame).
    frames : int
        Number of frames T.
    fps : float
        Frame rate of the scene, Hz (Table 1 uses a low rate: sparse, varied frames).
    first_frame : int
        Number of the first frame.
    region : {"circle", "pitch"}
        Where people move: a disc of ``region_radius_m``, or a ``pitch_size_m`` rectangle.
    region_radius_m : float
        Radius of the disc, metres (paper Table 1: 2.5 m).
    pitch_size_m : (float, float)
        Length (x) and width (y) of the pitch, metres.
    edge_margin_m : float
        The pelvis stays this far inside the region's edge, so whole bodies stay inside.
    height_range_m : (float, float)
        Standing heights are uniform in this range, metres.
    activity : (float, float, float)
        Relative frequencies of standing, walking and running bouts.
    walk_speed_mps, run_speed_mps : (float, float)
        Speed ranges of a walking and of a running bout, m/s.
    bout_s : float
        Mean duration of an activity bout, seconds.
    turn_noise_rad_s : float
        Standard deviation of the random turning rate, rad/s.
    personal_space_m : float
        People steer away from each other within this distance and never come closer than half
        of it (0 disables avoidance).
    follow_ball : float
        Weight of an attraction towards a wandering ball (pitch play; 0 disables).
    sim_hz : float
        Lowest integration rate of the trajectories, Hz.
    max_accel_mps2 : float or None
        Largest ground acceleration, m/s^2: each integration step changes a person's planar
        velocity (speeding up, slowing down and turning together) by at most this times the step,
        and the steering away from the region's edge starts far enough ahead to turn within it;
        everybody starts standing. Sprinters reach about 9-10 m/s^2. (The region's edge and the
        separation of people still stop whoever reaches them.) None (default): speeds relax towards a bout's target in
        0.8 s and turns are bounded by 3 rad/s whatever the speed, which at sprint speeds means
        turns no human can make.
    """

    people: int = 4
    frames: int = 100
    fps: float = 30.0
    first_frame: int = 0
    region: str = "circle"
    region_radius_m: float = 2.5
    pitch_size_m: tuple[float, float] = (105.0, 68.0)
    edge_margin_m: float = 0.3
    height_range_m: tuple[float, float] = (1.55, 1.95)
    activity: tuple[float, float, float] = (0.3, 0.7, 0.0)
    walk_speed_mps: tuple[float, float] = (0.8, 1.5)
    run_speed_mps: tuple[float, float] = (2.5, 5.5)
    bout_s: float = 4.0
    turn_noise_rad_s: float = 0.6
    personal_space_m: float = 0.8
    follow_ball: float = 0.0
    sim_hz: float = 30.0
    max_accel_mps2: float | None = None

    def __post_init__(self) -> None:
        if int(self.people) < 1:
            raise ValueError(f"people must be >= 1; got {self.people}")
        if int(self.frames) < 1:
            raise ValueError(f"frames must be >= 1; got {self.frames}")
        for name in ("fps", "sim_hz", "bout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)}")
        if self.region not in ("circle", "pitch"):
            raise ValueError(f"region must be 'circle' or 'pitch'; got {self.region!r}")
        if not self.region_radius_m > 0 or len(self.pitch_size_m) != 2 or min(self.pitch_size_m) <= 0:
            raise ValueError(f"region size must be positive; got radius {self.region_radius_m}, "
                             f"pitch {self.pitch_size_m}")
        inner = self.region_radius_m if self.region == "circle" else min(self.pitch_size_m) / 2
        if not 0 <= self.edge_margin_m < inner:
            raise ValueError(f"edge_margin_m must be in [0, {inner}); got {self.edge_margin_m}")
        _check_range("height_range_m", self.height_range_m, low=0.5)
        _check_range("walk_speed_mps", self.walk_speed_mps)
        _check_range("run_speed_mps", self.run_speed_mps)
        if len(self.activity) != 3 or min(self.activity) < 0 or sum(self.activity) <= 0:
            raise ValueError(f"activity must be 3 non-negative weights (idle, walk, run); got {self.activity}")
        for name in ("turn_noise_rad_s", "personal_space_m", "follow_ball"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0; got {getattr(self, name)}")
        if self.max_accel_mps2 is not None and not (math.isfinite(self.max_accel_mps2) and self.max_accel_mps2 > 0):
            raise ValueError(f"max_accel_mps2 must be > 0 (or None: unbounded); got {self.max_accel_mps2}")

    @property
    def half_extent_m(self) -> np.ndarray:
        """(2,) float: half size of the region's bounding box, metres."""
        if self.region == "circle":
            return np.array([self.region_radius_m, self.region_radius_m])
        return np.asarray(self.pitch_size_m, dtype=float) / 2


@dataclass(frozen=True, eq=False)
class PeopleMotion:
    """Simulated people over time (the 3D truth of a scene).

    Attributes
    ----------
    time_s : (T,) float64, seconds from the first frame.
    points : (T, P, J, 3) float64, metres, world frame; every joint present.
    heights_m : (P,) float64, standing heights.
    rest : (P, J, 3) float64, metres: rest poses (body frame), whose bones ``points`` keeps.
    heading_rad : (T, P) float64, facing direction counter-clockwise from +x.
    speed_mps : (T, P) float64, ground speed.
    activity : (T, P) int8, 0 standing, 1 walking, 2 running (the current bout).
    """

    time_s: np.ndarray
    points: np.ndarray
    heights_m: np.ndarray
    rest: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    activity: np.ndarray


def _inside(xy: np.ndarray, params: MotionParams) -> np.ndarray:
    """Project (..., 2) positions into the region shrunk by the edge margin."""
    half = params.half_extent_m - params.edge_margin_m
    if params.region == "circle":
        r = np.linalg.norm(xy, axis=-1, keepdims=True)
        return np.where(r > half[0], xy * (half[0] / np.maximum(r, 1e-12)), xy)
    return np.clip(xy, -half, half)


def _edge_distance(xy: np.ndarray, params: MotionParams) -> np.ndarray:
    """(..., 2) -> (...,) distance to the shrunk region's edge, metres (negative outside)."""
    half = params.half_extent_m - params.edge_margin_m
    if params.region == "circle":
        return half[0] - np.linalg.norm(xy, axis=-1)
    return np.min(half - np.abs(xy), axis=-1)


def initial_positions(params: MotionParams, rng: np.random.Generator, tries: int = 200) -> np.ndarray:
    """Start positions inside the region, kept apart by ``personal_space_m`` where possible.

    Returns
    -------
    (P, 2) float64, metres.
    """
    half = params.half_extent_m - params.edge_margin_m
    gap = max(params.personal_space_m, 0.0)
    out = np.zeros((params.people, 2))
    for p in range(params.people):
        cand = rng.uniform(-1.0, 1.0, size=(tries, 2)) * half
        if params.region == "circle":
            cand = cand[np.linalg.norm(cand, axis=1) <= half[0]]
        if p and len(cand):
            dist = np.linalg.norm(cand[:, None] - out[None, :p], axis=2).min(axis=1)
            ok = np.flatnonzero(dist >= gap)
            # Crowded regions: take the candidate farthest from everyone instead.
            cand = cand[ok[:1]] if ok.size else cand[[int(dist.argmax())]]
        out[p] = cand[0] if len(cand) else 0.0
    return out


def _unit(angle: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _limit_acceleration(speed0: np.ndarray, heading0: np.ndarray, speed: np.ndarray, heading: np.ndarray,
                        max_dv: float) -> tuple[np.ndarray, np.ndarray]:
    """The step's new speeds and headings with the change of planar velocity clipped to ``max_dv``
    (m/s); people within it keep theirs exactly."""
    v0 = speed0[:, None] * _unit(heading0)
    dv = speed[:, None] * _unit(heading) - v0
    norm = np.linalg.norm(dv, axis=1)
    over = norm > max_dv
    if not over.any():
        return speed, heading
    v = v0 + dv * np.where(over, max_dv / np.maximum(norm, 1e-12), 1.0)[:, None]
    new_speed = np.where(over, np.linalg.norm(v, axis=1), speed)
    turned = over & (new_speed > 1e-9)
    new_heading = np.where(turned, np.arctan2(v[:, 1], v[:, 0]), heading)
    return new_speed, new_heading


def _trajectories(params: MotionParams, rng: np.random.Generator):
    """Integrate positions, headings, speeds and gait phases; sampled once per frame."""
    P, T = int(params.people), int(params.frames)
    sub = max(1, math.ceil(params.sim_hz / params.fps - 1e-9))
    dt = 1.0 / (params.fps * sub)
    n_steps = (T - 1) * sub
    weights = np.asarray(params.activity, dtype=float) / sum(params.activity)
    cum = np.cumsum(weights)
    speed_range = np.array([(0.0, 0.0), params.walk_speed_mps, params.run_speed_mps])

    xy = initial_positions(params, rng)
    heading = rng.uniform(-np.pi, np.pi, P)
    mode = np.minimum(np.searchsorted(cum, rng.uniform(0, 1, P), side="right"), 2)
    target = speed_range[mode, 0] + rng.uniform(0, 1, P) * np.ptp(speed_range[mode], axis=1)
    # With an acceleration bound everybody starts standing (no one can be at full speed towards
    # the edge a few metres away); otherwise at the first bout's speed.
    speed = target.copy() if params.max_accel_mps2 is None else np.zeros(P)
    omega = np.zeros(P)
    cadence = rng.uniform(0.92, 1.08, P)
    phase = rng.uniform(-np.pi, np.pi, P)
    # All random draws up front, with shapes that do not depend on the outcome.
    u_switch = rng.uniform(0, 1, (n_steps, P))
    u_mode = rng.uniform(0, 1, (n_steps, P))
    u_speed = rng.uniform(0, 1, (n_steps, P))
    n_turn = rng.standard_normal((n_steps, P))
    n_ball = rng.standard_normal((n_steps, 2))

    half = params.half_extent_m - params.edge_margin_m
    turn_zone = min(1.2, 0.5 * half.min()) if params.region == "circle" else 8.0
    a_max = params.max_accel_mps2
    space = params.personal_space_m
    tau_turn, tau_speed, max_turn = 1.5, 0.8, 3.0
    ball = np.zeros(2)
    ball_vel = np.zeros(2)

    out_xy = np.empty((T, P, 2))
    out_heading = np.empty((T, P))
    out_speed = np.empty((T, P))
    out_phase = np.empty((T, P))
    out_mode = np.empty((T, P), dtype=np.int8)

    def record(k: int) -> None:
        out_xy[k], out_heading[k], out_speed[k], out_phase[k], out_mode[k] = xy, heading, speed, phase, mode

    record(0)
    for i in range(n_steps):
        speed_before, heading_before = speed, heading
        switch = u_switch[i] < dt / params.bout_s
        if switch.any():
            new = np.minimum(np.searchsorted(cum, u_mode[i], side="right"), 2)
            mode = np.where(switch, new, mode)
            lo, span = speed_range[mode, 0], np.ptp(speed_range[mode], axis=1)
            target = np.where(switch, lo + u_speed[i] * span, target)
        speed = speed + (target - speed) * (dt / tau_speed)

        # Steering: keep heading, turn inwards near the edge, away from close people, to the ball.
        desired = _unit(heading)
        margin = _edge_distance(xy, params)
        if a_max is not None:
            # A turn within a_max takes a radius of v^2 / a_max: look that far ahead for the edge.
            margin = np.minimum(margin, _edge_distance(xy + (speed ** 2 / a_max)[:, None] * _unit(heading), params))
        r = np.linalg.norm(xy, axis=1, keepdims=True)
        inward = -xy / np.maximum(r, 1e-9)
        desired = desired + 3.0 * np.clip(1.0 - margin / turn_zone, 0.0, 1.0)[:, None] ** 2 * inward
        if space > 0 and P > 1:
            diff = xy[:, None, :] - xy[None, :, :]
            dist = np.linalg.norm(diff, axis=2)
            np.fill_diagonal(dist, np.inf)
            push = np.clip(1.0 - dist / space, 0.0, None) / np.maximum(dist, 1e-9)
            desired = desired + 2.0 * np.einsum("pq,pqa->pa", push, diff)
        if params.follow_ball > 0:
            ball_vel = ball_vel * (1 - dt / 2.0) + 4.0 * math.sqrt(dt) * n_ball[i]
            ball = np.clip(ball + ball_vel * dt, -half, half)
            ball_vel = np.where(np.abs(ball) >= half, -ball_vel, ball_vel)
            to_ball = ball - xy
            d_ball = np.linalg.norm(to_ball, axis=1, keepdims=True)
            pull = params.follow_ball * np.clip((d_ball - 5.0) / 15.0, 0.0, 1.0)
            desired = desired + pull * to_ball / np.maximum(d_ball, 1e-9)
        steer = 3.0 * _wrap(np.arctan2(desired[:, 1], desired[:, 0]) - heading)
        # Ornstein-Uhlenbeck turning rate: smooth, with standard deviation turn_noise_rad_s.
        omega = omega * (1 - dt / tau_turn) + params.turn_noise_rad_s * math.sqrt(2 * dt / tau_turn) * n_turn[i]
        mobility = np.where(mode == 0, 0.3, 1.0)
        heading = _wrap(heading + np.clip(mobility * omega + steer, -max_turn, max_turn) * dt)

        if a_max is not None:
            speed, heading = _limit_acceleration(speed_before, heading_before, speed, heading, a_max * dt)
        xy = xy + speed[:, None] * _unit(heading) * dt
        if space > 0 and P > 1:
            # Hard separation: nobody walks through anybody.
            diff = xy[:, None, :] - xy[None, :, :]
            dist = np.linalg.norm(diff, axis=2)
            np.fill_diagonal(dist, np.inf)
            overlap = np.clip(0.5 * space - dist, 0.0, None) / np.maximum(dist, 1e-9)
            xy = xy + 0.5 * np.einsum("pq,pqa->pa", overlap, diff)
        xy = _inside(xy, params)
        phase = phase + 2 * np.pi * cadence * (0.6 + 0.23 * speed) * dt
        if (i + 1) % sub == 0:
            record((i + 1) // sub)
    return out_xy, out_heading, out_speed, _wrap(out_phase), out_mode


def simulate_people(params: MotionParams, rng: np.random.Generator,
                    skeleton: Skeleton | str = "body25") -> PeopleMotion:
    """Simulate ``params.people`` people for ``params.frames`` frames.

    Parameters
    ----------
    params : MotionParams
    rng : numpy.random.Generator
        The only source of randomness.
    skeleton : Skeleton or str
        Must be ``body25``.

    Returns
    -------
    PeopleMotion

    Example
    -------
    >>> m = simulate_people(MotionParams(people=2, frames=5), np.random.default_rng(0))
    >>> m.points.shape
    (5, 2, 25, 3)
    """
    skel = get_skeleton(skeleton)
    P = int(params.people)
    heights = rng.uniform(*params.height_range_m, P)
    width = rng.uniform(0.92, 1.08, P)
    deg = np.pi / 180
    style = {
        "sway_hz": rng.uniform(0.15, 0.4, P), "sway_phase": rng.uniform(-np.pi, np.pi, P),
        "look_hz": rng.uniform(0.05, 0.2, P), "look_phase": rng.uniform(-np.pi, np.pi, P),
        "look_amp": rng.uniform(10, 35, P) * deg,
        "gesture_hz": rng.uniform(0.05, 0.25, P), "gesture_phase": rng.uniform(-np.pi, np.pi, P),
        "gesture_amp": rng.choice([0.0, 1.0], P, p=[0.4, 0.6]) * rng.uniform(20, 80, P) * deg,
        "arm_abd": rng.uniform(4, 12, P) * deg, "elbow_rest": rng.uniform(8, 50, P) * deg,
        "stance_abd": rng.uniform(2, 6, P) * deg,
    }
    xy, heading, speed, phase, mode = _trajectories(params, rng)
    T = int(params.frames)
    time_s = np.arange(T) / params.fps
    walk = np.clip(speed / 1.0, 0.0, 1.0)
    run = np.clip((speed - 2.0) / 1.5, 0.0, 1.0)
    angles, lift = gait_angles(phase, walk, run, time_s, style)
    rest = rest_pose(heights, width, skel)
    root = np.concatenate([xy, np.zeros((T, P, 1))], axis=-1)
    points = articulate(rest, angles, heading, root, skel)
    points = place_on_ground(points, heights, lift * heights[None, :], skel)
    return PeopleMotion(time_s, points, heights, rest, heading, speed, mode)
