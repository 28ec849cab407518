"""The tracking stage's parameters (paper 3.3, Algorithm 2): the link rule and its tolerances (tau_S),
tau_L, tau_J and the filters'."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TrackingParams", "LINK_RULES"]

#: The link rules: ``"predicted"`` (skeletrack's: against a constant-velocity prediction) and
#: ``"speed"`` (the paper's tau_S as one speed bound from the last position).
LINK_RULES = ("predicted", "speed")


@dataclass(frozen=True)
class TrackingParams:
    """Parameters of tracking (paper 3.3, Algorithm 2).

    Attributes
    ----------
    enabled : bool
        Link skeletons into tracks (off: every skeleton is a track of one frame).
    max_gap_frames : int
        The paper's delta_max: the longest gap a link may bridge, frames. It is also the latency
        of the incremental tracker.
    link_rule : {"predicted", "speed"}
        What a link and the jump test measure a skeleton against: ``"predicted"``, where the
        track is heading (constant velocity from its recent frames), within
        :meth:`motion_tolerance_m`; ``"speed"``, the paper's: the last position, within
        ``tau_S = noise_m + max_speed_mps * gap / fps`` (:meth:`tau_s`). (The track guidance
        measures against a constant-velocity prediction under either.)
    max_speed_mps : float
        The speed rule's fastest plausible mean joint speed, metres per second.
    noise_m : float
        The speed rule's part of tau_S that does not grow with the gap: triangulation noise, metres.
    predicted_noise_m : float
        The predicted rule's part of the tolerance that does not grow with the gap: how far apart
        (Eq. 12) two skeletons of one person standing still may be, metres (triangulation noise,
        joints the detector misplaces).
    max_accel_mps2 : float
        The predicted rule: the largest acceleration of a person's body, m/s^2 (sprinters reach
        9-10); a prediction's error grows with it as the square of the gap.
    limb_speed_ratio : float
        The predicted rule: how fast limbs move relative to the body, as a fraction of the body's
        speed (the prediction moves the whole skeleton with the body; a sprinter's feet and hands
        do not follow it).
    limb_reach_m : float
        The predicted rule: the most the limbs' motion relative to the body adds to the tolerance,
        metres (after half a stride they swing back).
    top_speed_mps : float
        The predicted rule: the fastest a person runs, m/s; it bounds the first link of a track,
        which has no velocity yet, as the speed rule does.
    velocity_window_frames : int
        The predicted rule: a track's velocity is its mean joint displacement from the oldest of
        its measured skeletons within this many frames (at least the one before), per frame.
    fps : float
        Frame rate used when the input does not state one.
    min_length_frames : int
        The paper's tau_L: shorter tracks are culled (30); a sequence shorter than that keeps the
        tracks that span all of it.
    min_mean_joints : float
        The paper's tau_J: tracks with fewer joints per frame on average are culled (5).
    drop_jumps : bool
        Drop joints farther than tau_S from the same joint in both neighbouring frames.
    joint_gap_frames : int
        Interpolate a joint missing for up to this many consecutive frames (the paper: 1).
    fill_gaps : bool
        Fill the frames a link skipped by linear interpolation between its ends.
    smooth : bool
        Apply the 3-frame triangle filter (1/4, 1/2, 1/4).
    smooth_max_interval_s : float
        The filter only runs when frames are at most this far apart, seconds: it is a video-rate
        filter, and at a few frames per second it would average poses half a second apart.
    guide_association : bool
        Predict every track into the next frame and give it the 2D poses that match it (2D-3D cost,
        one pose per camera) before the pairwise search, as Chen et al. (2020) do.
    guide_gate_m : float
        Largest mean 2D-3D distance (Eq. 2) of a pose to a predicted skeleton that it may join, metres.
    """

    enabled: bool = True
    max_gap_frames: int = 10
    link_rule: str = "predicted"
    max_speed_mps: float = 6.0
    noise_m: float = 0.1
    predicted_noise_m: float = 0.3
    max_accel_mps2: float = 10.0
    limb_speed_ratio: float = 0.5
    limb_reach_m: float = 0.5
    top_speed_mps: float = 12.5
    velocity_window_frames: int = 4
    fps: float = 30.0
    min_length_frames: int = 30
    min_mean_joints: float = 5.0
    drop_jumps: bool = True
    joint_gap_frames: int = 1
    fill_gaps: bool = True
    smooth: bool = True
    smooth_max_interval_s: float = 0.05
    guide_association: bool = True
    guide_gate_m: float = 0.1

    @property
    def guided(self) -> bool:
        """Tracks guide the association: tracking on and ``guide_association``."""
        return self.enabled and self.guide_association

    def __post_init__(self) -> None:
        if self.max_gap_frames < 1:
            raise ValueError(f"max_gap_frames must be >= 1; got {self.max_gap_frames}")
        if self.joint_gap_frames < 0:
            raise ValueError(f"joint_gap_frames must be >= 0; got {self.joint_gap_frames}")
        if self.max_gap_frames < self.joint_gap_frames + 2:
            raise ValueError("max_gap_frames must be at least joint_gap_frames + 2 (the filters' reach); "
                             f"got {self.max_gap_frames} and {self.joint_gap_frames}")
        if self.link_rule not in LINK_RULES:
            raise ValueError(f"link_rule must be one of {', '.join(map(repr, LINK_RULES))}; got {self.link_rule!r}")
        for name in ("max_speed_mps", "noise_m", "fps", "guide_gate_m", "smooth_max_interval_s", "max_accel_mps2",
                     "top_speed_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)}")
        for name in ("predicted_noise_m", "limb_speed_ratio", "limb_reach_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0; got {getattr(self, name)}")
        if not 1 <= self.velocity_window_frames <= self.max_gap_frames:
            raise ValueError(f"velocity_window_frames must be in [1, max_gap_frames = {self.max_gap_frames}]; "
                             f"got {self.velocity_window_frames}")
        if self.min_length_frames < 1 or self.min_mean_joints < 0:
            raise ValueError("min_length_frames must be >= 1 and min_mean_joints >= 0")

    @property
    def predicted(self) -> bool:
        """The predicted link rule (``link_rule == "predicted"``)."""
        return self.link_rule == "predicted"

    def tau_s(self, gap_frames, fps: float | None = None):
        """The speed rule's tau_S for a gap of this many frames, metres (also the predicted rule's
        bound on a track's first link, with ``top_speed_mps``: :meth:`first_link_m`)."""
        return self.noise_m + self.max_speed_mps * np.asarray(gap_frames, dtype=float) / (fps or self.fps)

    def first_link_m(self, gap_frames, fps: float | None = None):
        """The predicted rule's bound on the first link of a track (no velocity yet), metres:
        ``predicted_noise_m + top_speed_mps * gap / fps``."""
        return self.predicted_noise_m + self.top_speed_mps * np.asarray(gap_frames, dtype=float) / (fps or self.fps)

    def motion_tolerance_m(self, gap_s, speed_mps, curve_s2):
        """The predicted rule's tolerance: how far a skeleton (or joint) may plausibly be from a
        constant-velocity prediction of it, metres.

        ``predicted_noise_m + min(limb_speed_ratio * speed_mps * gap_s, limb_reach_m) +
        max_accel_mps2 * curve_s2 / 2``: noise; the limbs, which move relative to the body at a
        speed proportional to the body's, up to a reach; and the body's acceleration. ``curve_s2`` is the product of the
        prediction's distances in time to the two frames its velocity line is drawn through: a
        straight line through x(t0) and x(t1) misses x(t) by at most ``max|x''| / 2 * |(t - t0)(t - t1)|``
        (the Lagrange remainder), so predicting ``gap_s`` ahead from a velocity measured over
        ``span_s`` gives ``gap_s * (gap_s + span_s)``, and interpolating between neighbours ``t1``
        and ``t2`` away gives ``t1 * t2``.

        Parameters
        ----------
        gap_s : array-like, seconds from the skeleton predicted from
        speed_mps : array-like, the body's speed, m/s
        curve_s2 : array-like, seconds^2
        """
        limbs = self.limb_speed_ratio * np.asarray(speed_mps, dtype=float) * np.asarray(gap_s, dtype=float)
        return (self.predicted_noise_m + np.minimum(limbs, self.limb_reach_m)
                + 0.5 * self.max_accel_mps2 * np.asarray(curve_s2, dtype=float))

    @property
    def reach(self) -> int:
        """How many measured frames around a frame its filtered value depends on."""
        return self.joint_gap_frames + 2
