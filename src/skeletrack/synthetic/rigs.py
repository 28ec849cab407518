"""Camera rigs of synthetic scenes: a ring looking at its centre, and cameras around a pitch.

Cameras follow :mod:`skeletrack.camera`'s conventions (``x_cam = R x_world + t``, x right, y down,
z forward). Intrinsics come from a horizontal field of view; some cameras may get mild radial
distortion ``(k1, k2, 0, 0, 0)`` so that the undistortion path is exercised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import Camera, Rig

__all__ = ["RigParams", "intrinsics_from_fov", "look_at", "ring_angles_deg", "ring_rig", "pitch_rig",
           "build_rig", "rotation_about", "perturb_rig", "draw_time_offsets"]


@dataclass(frozen=True)
class RigParams:
    """Where the cameras are and what lenses they have.

    Attributes
    ----------
    layout : {"ring", "pitch"}
        Cameras on a circle looking at its centre, or around a pitch (ellipse behind its edges).
    cameras : int
        Number of cameras C.
    baseline : {"wide", "narrow"}
        Ring only: equally spaced around the circle, or ``spacing_deg`` apart (paper Table 1).
    spacing_deg : float
        Angular spacing of a narrow ring, degrees (paper: 10).
    ring_radius_m : float
        Radius of the ring, metres (paper: 5).
    camera_height_m : (float, float)
        Camera heights are uniform in this range, metres.
    look_at_height_m : float
        Height of the point the cameras aim at, metres.
    aim_jitter_m : float
        Standard deviation of a random horizontal offset of that point, metres.
    angle_jitter_deg : float
        Standard deviation of a random offset of each camera's position angle, degrees.
    standoff_m : (float, float)
        Pitch only: distance of the cameras behind the pitch edge, metres.
    hfov_deg : (float, float)
        Horizontal fields of view are uniform in this range, degrees.
    image_size : (int, int)
        Width and height in pixels.
    distorted_fraction : float
        Share of the cameras given radial distortion.
    k1_range, k2_range : (float, float)
        Ranges of the radial distortion coefficients of those cameras.
    rotation_error_deg : float
        Calibration error of the *given* rig (the scene's ``rig``, what ``skeletrack synth``
        writes): every camera turned about its own centre by this angle, about a random axis,
        degrees. The truth keeps the exact rig (``SceneTruth.rig``).
    translation_error_m : float
        Every given camera centre moved by this distance in a random direction, metres.
    focal_error : float
        Every given focal length scaled by ``1 +/- focal_error`` (random sign; fx and fy alike).
    time_offset_max_frames : int
        Cameras out of step: each camera but the first gets a whole offset d drawn uniformly in
        ``[-time_offset_max_frames, time_offset_max_frames]``; its frame f shows the instant of the
        first camera's frame ``f + d`` (``SceneTruth.time_offsets_frames``).
    """

    layout: str = "ring"
    cameras: int = 4
    baseline: str = "wide"
    spacing_deg: float = 10.0
    ring_radius_m: float = 5.0
    camera_height_m: tuple[float, float] = (1.8, 2.2)
    look_at_height_m: float = 1.0
    aim_jitter_m: float = 0.0
    angle_jitter_deg: float = 0.0
    standoff_m: tuple[float, float] = (6.0, 15.0)
    hfov_deg: tuple[float, float] = (80.0, 80.0)
    image_size: tuple[int, int] = (1920, 1080)
    distorted_fraction: float = 0.0
    k1_range: tuple[float, float] = (-0.10, -0.02)
    k2_range: tuple[float, float] = (0.0, 0.02)
    rotation_error_deg: float = 0.0
    translation_error_m: float = 0.0
    focal_error: float = 0.0
    time_offset_max_frames: int = 0

    def __post_init__(self) -> None:
        if self.layout not in ("ring", "pitch"):
            raise ValueError(f"layout must be 'ring' or 'pitch'; got {self.layout!r}")
        if int(self.cameras) < 1:
            raise ValueError(f"cameras must be >= 1; got {self.cameras}")
        if self.baseline not in ("wide", "narrow"):
            raise ValueError(f"baseline must be 'wide' or 'narrow'; got {self.baseline!r}")
        span = self.spacing_deg * (int(self.cameras) - 1)
        if self.layout == "ring" and self.baseline == "narrow" and (self.spacing_deg <= 0 or span >= 360):
            raise ValueError(f"a narrow ring of {self.cameras} cameras {self.spacing_deg} degrees apart "
                             "does not fit in 360 degrees")
        if not self.ring_radius_m > 0:
            raise ValueError(f"ring_radius_m must be > 0; got {self.ring_radius_m}")
        for name in ("camera_height_m", "standoff_m", "hfov_deg", "k1_range", "k2_range"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name} must be (low, high) with low <= high; got {(lo, hi)}")
        if not (1.0 <= self.hfov_deg[0] and self.hfov_deg[1] < 150.0):
            raise ValueError(f"hfov_deg must lie in [1, 150); got {self.hfov_deg}")
        if min(self.image_size) < 1 or len(self.image_size) != 2:
            raise ValueError(f"image_size must be (width, height) > 0; got {self.image_size}")
        if not 0.0 <= self.distorted_fraction <= 1.0:
            raise ValueError(f"distorted_fraction must be in [0, 1]; got {self.distorted_fraction}")
        if self.k2_range[0] < 0 or self.k1_range[1] > 0.3:
            raise ValueError("k1_range must stay <= 0.3 and k2_range >= 0 (mild, invertible distortion); "
                             f"got k1 {self.k1_range}, k2 {self.k2_range}")
        for name in ("aim_jitter_m", "angle_jitter_deg", "look_at_height_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0; got {getattr(self, name)}")
        for name, top in (("rotation_error_deg", 90.0), ("translation_error_m", math.inf), ("focal_error", 0.5)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v < top):
                raise ValueError(f"{name} must be a number in [0, {top:g}); got {v!r}")
        m = self.time_offset_max_frames
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 0:
            raise ValueError(f"time_offset_max_frames must be a whole number >= 0; got {m!r}")


def intrinsics_from_fov(hfov_deg: float, size: tuple[int, int]) -> np.ndarray:
    """(3, 3) K of square pixels with the principal point at the image centre.

    ``f = (w / 2) / tan(hfov / 2)`` px; the pixel origin is the top-left pixel's centre, so the
    centre is ``((w - 1) / 2, (h - 1) / 2)``.
    """
    w, h = size
    f = 0.5 * w / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])


def look_at(center: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-from-world ``(R, t)`` of a level camera at ``center`` looking at ``target``.

    Parameters
    ----------
    center, target : (3,) float, metres (not on one vertical line)

    Returns
    -------
    R : (3, 3) float64
    t : (3,) float64, metres
    """
    center = np.asarray(center, dtype=float)
    z = np.asarray(target, dtype=float) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the camera looks straight up or down; give a target off the vertical")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ center


def _camera(i: int, center, target, hfov_deg: float, size, dist) -> Camera:
    R, t = look_at(center, target)
    return Camera(f"cam_{i + 1:02d}", intrinsics_from_fov(hfov_deg, size), R, t,
                  np.zeros(0) if dist is None else np.asarray(dist, float), size)


def ring_angles_deg(cameras: int, baseline: str = "wide", spacing_deg: float = 10.0,
                    start_deg: float = 0.0) -> np.ndarray:
    """(C,) position angles of a ring, degrees: equally spaced (``"wide"``) or ``spacing_deg`` apart
    and centred on ``start_deg`` (``"narrow"``)."""
    C = int(cameras)
    if baseline == "wide":
        return start_deg + 360.0 * np.arange(C) / C
    if baseline == "narrow":
        return start_deg + spacing_deg * (np.arange(C) - (C - 1) / 2)
    raise ValueError(f"baseline must be 'wide' or 'narrow'; got {baseline!r}")


def ring_rig(cameras: int, *, radius_m: float = 5.0, heights_m: np.ndarray | float = 2.0,
             angles_deg: np.ndarray | None = None, targets: np.ndarray | None = None,
             hfov_deg: np.ndarray | float = 80.0, size: tuple[int, int] = (1920, 1080),
             dists: list | None = None) -> Rig:
    """Cameras on a horizontal circle around the origin, looking at the centre.

    Parameters
    ----------
    cameras : int
    radius_m : float
    heights_m : float or (C,) float, metres
    angles_deg : (C,) float, optional
        Position angles (default equally spaced from 0, see :func:`ring_angles_deg`).
    targets : (C, 3) float, metres, optional
        Aim points (default ``(0, 0, 1)``).
    hfov_deg : float or (C,) float
    size : (int, int)
    dists : list of (5,) float or None, optional
        Per camera distortion.

    Returns
    -------
    Rig with cameras ``cam_01``, ``cam_02``...

    Example
    -------
    >>> rig = ring_rig(8, angles_deg=ring_angles_deg(8, "narrow"))
    >>> len(rig), rig.names[0]
    (8, 'cam_01')
    """
    C = int(cameras)
    a = np.radians(ring_angles_deg(C) if angles_deg is None else np.asarray(angles_deg, float))
    heights = np.broadcast_to(np.asarray(heights_m, float), (C,))
    fov = np.broadcast_to(np.asarray(hfov_deg, float), (C,))
    aim = np.tile([0.0, 0.0, 1.0], (C, 1)) if targets is None else np.asarray(targets, float)
    dists = dists or [None] * C
    centers = np.stack([radius_m * np.cos(a), radius_m * np.sin(a), heights], axis=1)
    return Rig(_camera(i, centers[i], aim[i], fov[i], size, dists[i]) for i in range(C))


def pitch_rig(cameras: int, *, pitch_size_m: tuple[float, float] = (105.0, 68.0),
              standoff_m: np.ndarray | float = 10.0, heights_m: np.ndarray | float = 15.0,
              angles_deg: np.ndarray | None = None, hfov_deg: np.ndarray | float = 50.0,
              size: tuple[int, int] = (1920, 1080), dists: list | None = None,
              aim_height_m: float = 1.0) -> Rig:
    """Cameras around a pitch, behind its edges, each looking at the part of the pitch before it.

    Camera i sits at angle ``a_i`` on the ellipse of half axes ``(L / 2 + s_i, W / 2 + s_i)``
    (``s_i`` the standoff) and aims at ``0.5 (L / 2 cos b_i, W / 2 sin b_i)`` with
    ``b_i = a_i -/+ 0.6 rad`` alternately: neighbouring cameras look across each other at
    different parts of the pitch, so that every spot is seen from several sides (12 cameras of
    45-60 degrees see every spot of a 105 x 68 m pitch from at least 3).

    Parameters
    ----------
    cameras : int
    pitch_size_m : (float, float)
        Length (along x) and width, metres.
    standoff_m, heights_m, hfov_deg : float or (C,) float
    angles_deg : (C,) float, optional
        Position angles (default equally spaced, starting at 15 degrees).
    size : (int, int)
    dists : list of (5,) float or None, optional
    aim_height_m : float

    Returns
    -------
    Rig
    """
    C = int(cameras)
    hx, hy = pitch_size_m[0] / 2, pitch_size_m[1] / 2
    a = np.radians(15.0 + 360.0 * np.arange(C) / C if angles_deg is None else np.asarray(angles_deg, float))
    s = np.broadcast_to(np.asarray(standoff_m, float), (C,))
    heights = np.broadcast_to(np.asarray(heights_m, float), (C,))
    fov = np.broadcast_to(np.asarray(hfov_deg, float), (C,))
    dists = dists or [None] * C
    centers = np.stack([(hx + s) * np.cos(a), (hy + s) * np.sin(a), heights], axis=1)
    b = a + np.where(np.arange(C) % 2 == 0, -0.6, 0.6)
    targets = np.stack([0.5 * hx * np.cos(b), 0.5 * hy * np.sin(b), np.full(C, aim_height_m)], axis=1)
    return Rig(_camera(i, centers[i], targets[i], fov[i], size, dists[i]) for i in range(C))


def _distortions(params: RigParams, rng: np.random.Generator) -> list:
    C = int(params.cameras)
    k1 = rng.uniform(*params.k1_range, C)
    k2 = rng.uniform(*params.k2_range, C)
    chosen = rng.permutation(C)[: int(round(params.distorted_fraction * C))]
    out: list = [None] * C
    for c in chosen:
        out[c] = np.array([k1[c], k2[c], 0.0, 0.0, 0.0])
    return out


def build_rig(params: RigParams, pitch_size_m: tuple[float, float], rng: np.random.Generator) -> Rig:
    """The rig ``params`` describes, with its random heights, lenses and jitters drawn from ``rng``.

    Parameters
    ----------
    params : RigParams
    pitch_size_m : (float, float)
        Pitch size for the ``"pitch"`` layout (ignored by the ring).
    rng : numpy.random.Generator

    Returns
    -------
    Rig
    """
    C = int(params.cameras)
    heights = rng.uniform(*params.camera_height_m, C)
    fov = rng.uniform(*params.hfov_deg, C)
    jitter = rng.standard_normal(C) * params.angle_jitter_deg
    aim = rng.standard_normal((C, 2)) * params.aim_jitter_m
    dists = _distortions(params, rng)
    if params.layout == "ring":
        start = float(rng.uniform(0.0, 360.0))
        angles = ring_angles_deg(C, params.baseline, params.spacing_deg, start) + jitter
        targets = np.concatenate([aim, np.full((C, 1), params.look_at_height_m)], axis=1)
        return ring_rig(C, radius_m=params.ring_radius_m, heights_m=heights, angles_deg=angles,
                        targets=targets, hfov_deg=fov, size=params.image_size, dists=dists)
    standoff = rng.uniform(*params.standoff_m, C)
    angles = 15.0 + 360.0 * np.arange(C) / C + jitter
    return pitch_rig(C, pitch_size_m=pitch_size_m, standoff_m=standoff, heights_m=heights, angles_deg=angles,
                     hfov_deg=fov, size=params.image_size, dists=dists, aim_height_m=params.look_at_height_m)


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_rad`` about the unit ``axis`` (Rodrigues' formula)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def perturb_rig(rig: Rig, rotation_deg: float, translation_m: float, focal_error: float,
                rng: np.random.Generator) -> Rig:
    """The rig as a user's imperfect calibration gives it: every camera off by the same amounts.

    Camera c is turned about its own centre by ``rotation_deg`` about an axis uniform on the sphere
    (``R' = dR R``), its centre moved by ``translation_m`` in a direction uniform on the sphere, and
    its focal lengths scaled by ``1 + s focal_error`` with a random sign s (principal point,
    distortion and size kept). The draws depend on ``rng`` only, so a magnitude scales them.

    Parameters
    ----------
    rig : Rig
    rotation_deg : float, degrees
    translation_m : float, metres
    focal_error : float, relative
    rng : numpy.random.Generator

    Returns
    -------
    Rig, the same names and order.
    """
    C = len(rig)
    axes = rng.standard_normal((C, 3))
    moves = rng.standard_normal((C, 3))
    signs = np.where(rng.uniform(size=C) < 0.5, -1.0, 1.0)
    out = []
    for c, cam in enumerate(rig):
        R = rotation_about(axes[c], np.radians(rotation_deg)) @ cam.R
        centre = cam.center + translation_m * moves[c] / np.linalg.norm(moves[c])
        K = cam.K.copy()
        K[0, 0] *= 1.0 + signs[c] * focal_error
        K[1, 1] *= 1.0 + signs[c] * focal_error
        out.append(Camera(cam.name, K, R, -R @ centre, cam.dist, cam.size, cam.fisheye))
    return Rig(out)


def draw_time_offsets(cameras: int, max_frames: int, rng: np.random.Generator) -> np.ndarray:
    """(C,) int64 whole time offsets: 0 for the first camera, uniform in ``[-max, max]`` for the others."""
    out = np.zeros(int(cameras), dtype=np.int64)
    if max_frames > 0 and cameras > 1:
        out[1:] = rng.integers(-int(max_frames), int(max_frames) + 1, int(cameras) - 1)
    return out
