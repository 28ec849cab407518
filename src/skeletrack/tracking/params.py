"""The tracking stage's parameters (paper 3.3, Algorithm 2): tau_S, tau_L, tau_J and the filters'."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TrackingParams"]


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
    max_speed_mps : float
        The fastest plausible mean joint speed, metres per second (tau_S grows with the gap).
    noise_m : float
        Part of tau_S that does not grow with the gap: triangulation noise, metres.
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
    max_speed_mps: float = 6.0
    noise_m: float = 0.1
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
        for name in ("max_speed_mps", "noise_m", "fps", "guide_gate_m", "smooth_max_interval_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)}")
        if self.min_length_frames < 1 or self.min_mean_joints < 0:
            raise ValueError("min_length_frames must be >= 1 and min_mean_joints >= 0")

    def tau_s(self, gap_frames, fps: float | None = None):
        """tau_S for a gap of this many frames, metres."""
        return self.noise_m + self.max_speed_mps * np.asarray(gap_frames, dtype=float) / (fps or self.fps)

    @property
    def reach(self) -> int:
        """How many measured frames around a frame its filtered value depends on."""
        return self.joint_gap_frames + 2
