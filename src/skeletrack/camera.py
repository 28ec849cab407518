"""Calibrated cameras and rigs.

Conventions (OpenCV's): ``x_cam = R @ x_world + t`` with ``R`` and ``t`` the camera-from-world
rotation and translation, metres; pixels with the origin at the top-left pixel's centre; the
pinhole distortion model ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])`` and the fisheye (equidistant)
model ``(k1, k2, k3, k4)`` of ``cv2.fisheye``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Iterable, Iterator, Sequence

import numpy as np

__all__ = ["Camera", "Rig", "check_rotation", "rotation_from_vector"]

# OpenCV is imported where a lens has distortion (its point undistortion), not before: importing
# it takes 0.06 s, a twentieth of a short run on a distortion-free rig.
_UNDISTORT_STOP = (50, 1e-12)  # iterations, epsilon of cv2's TERM_CRITERIA_COUNT | TERM_CRITERIA_EPS


def rotation_from_vector(rvec) -> np.ndarray:
    """(3, 3) rotation of a Rodrigues (axis-angle) vector of 3 values, radians.

    The arithmetic of ``cv2.Rodrigues``, operation for operation (the unit axis as the vector times
    the reciprocal of its norm, then ``cos I + (1 - cos) k k^T + sin [k]x``), so that a calibration
    reads bit for bit as it did through OpenCV, without importing it.
    """
    r = np.asarray(rvec, dtype=float).reshape(3)
    theta = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if theta < np.finfo(float).eps:
        return np.eye(3)
    c, s = math.cos(theta), math.sin(theta)
    k = r * (1.0 / theta)
    x, y, z = k
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return c * np.eye(3) + (1.0 - c) * np.outer(k, k) + s * skew


def check_rotation(R: np.ndarray, name: str = "R", tol: float = 1e-3) -> np.ndarray:
    """Return ``R`` as a proper (3, 3) rotation, re-orthonormalised when within ``tol``.

    Raises
    ------
    ValueError
        If ``R`` is not 3x3, not finite, or not a rotation within ``tol`` (``R R^T = I``, det +1).
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation; got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name} has non-finite values")
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > tol or np.linalg.det(R) < 0:
        raise ValueError(
            f"{name} is not a rotation matrix (max |R R^T - I| = {err:.3g}, det = {np.linalg.det(R):.3g})"
        )
    u, _, vt = np.linalg.svd(R)
    return u @ vt


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated, fixed camera.

    Parameters
    ----------
    name : str
        Camera name as in the calibration file.
    K : (3, 3) float64
        Intrinsics, pixels: ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    R : (3, 3) float64
        Camera-from-world rotation.
    t : (3,) float64, metres
        Camera-from-world translation.
    dist : (N,) float64
        OpenCV distortion coefficients (N = 0, 4, 5, 8 for pinhole; 4 for fisheye).
    size : (int, int)
        Image width and height in pixels.
    fisheye : bool
        Use the equidistant fisheye model of ``cv2.fisheye``.
    time_offset_frames : float
        Synchronisation: this camera's frame f shows the same instant as the rig's first camera's
        frame ``f + time_offset_frames`` (0 for the first camera and for a synchronised rig).

    Raises
    ------
    ValueError
        For a singular or malformed ``K``, a non-rotation ``R``, non-finite values, a bad size, a
        distortion vector of the wrong length or a non-finite time offset.
    """

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))
    size: tuple[int, int] = (0, 0)
    fisheye: bool = False
    time_offset_frames: float = 0.0

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        where = f"camera {self.name!r}"
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"{where}: K must be a finite 3x3 matrix; got {np.asarray(self.K).tolist()}")
        if abs(K[2, 2]) < 1e-12 or np.any(np.abs(K[[1, 2, 2], [0, 0, 1]]) > 1e-9 * max(1.0, abs(K[2, 2]))):
            raise ValueError(f"{where}: K must be upper triangular with K[2,2] != 0; got {K.tolist()}")
        K = K / K[2, 2]
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"{where}: K is singular or has non-positive focal lengths (fx={K[0, 0]}, fy={K[1, 1]})")
        R = check_rotation(self.R, f"{where}: R")
        t = np.asarray(self.t, dtype=float).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"{where}: t must be 3 finite values; got {np.asarray(self.t).tolist()}")
        dist = np.asarray(self.dist, dtype=float).reshape(-1)
        allowed = (0, 4) if self.fisheye else (0, 4, 5, 8)
        if dist.size not in allowed or not np.all(np.isfinite(dist)):
            raise ValueError(
                f"{where}: distortion must have {' or '.join(map(str, allowed))} finite values; got {dist.tolist()}"
            )
        w, h = (int(v) for v in self.size)
        if w < 0 or h < 0:
            raise ValueError(f"{where}: image size must be non-negative; got {self.size}")
        offset = self.time_offset_frames
        if isinstance(offset, (bool, np.bool_)) or not isinstance(offset, (int, float, np.integer, np.floating)) \
                or not np.isfinite(offset):
            raise ValueError(f"{where}: time_offset_frames must be a finite number of frames; got {offset!r}")
        for attr, value in (("K", K), ("R", R), ("t", t), ("dist", dist)):
            value.setflags(write=False)
            object.__setattr__(self, attr, value)
        object.__setattr__(self, "size", (w, h))
        object.__setattr__(self, "time_offset_frames", float(offset))

    @classmethod
    def from_projection(cls, name: str, P: np.ndarray, size: tuple[int, int] = (0, 0)) -> "Camera":
        """Decompose a 3x4 projection matrix ``P ~ K [R | t]`` (world metres to pixels).

        Raises
        ------
        ValueError
            If ``P`` is not 3x4, not finite, or its left 3x3 block is singular.
        """
        P = np.asarray(P, dtype=float)
        if P.shape != (3, 4) or not np.all(np.isfinite(P)):
            raise ValueError(f"camera {name!r}: projection matrix must be finite 3x4; got shape {P.shape}")
        M = P[:, :3]
        if abs(np.linalg.det(M)) <= 1e-12 * np.abs(M).max() ** 3:  # "<=": an all-zero block too
            raise ValueError(f"camera {name!r}: projection matrix has a singular 3x3 block")
        if np.linalg.det(M) < 0:
            # P is defined up to scale; the sign that makes det(M) > 0 gives a proper rotation.
            P, M = -P, -M
        K, R = _rq(M)
        d = np.diag(np.sign(np.diag(K)))
        K, R = K @ d, d @ R
        t = np.linalg.solve(K, P[:, 3])
        K = K / K[2, 2]
        return cls(name, K, R, t, size=size)

    # ----- derived quantities --------------------------------------------------------------
    @cached_property
    def center(self) -> np.ndarray:
        """(3,) float64, metres: the camera centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    @cached_property
    def P(self) -> np.ndarray:
        """(3, 4) float64: the projection matrix ``K [R | t]`` of the undistorted image."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @cached_property
    def _pixel_to_normalised(self) -> np.ndarray:
        """(2, 2): ``inv(K[:2, :2]).T``, the linear part of pixels to distorted normalised coordinates."""
        return np.linalg.inv(self.K[:2, :2]).T

    @property
    def has_distortion(self) -> bool:
        return bool(self.dist.size) and bool(np.any(self.dist != 0))

    @property
    def focal_px(self) -> float:
        """Mean focal length in pixels, to turn pixel tolerances into angles."""
        return float(0.5 * (self.K[0, 0] + self.K[1, 1]))

    # ----- geometry ------------------------------------------------------------------------
    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """(..., 3) world points to (..., 3) camera coordinates, metres."""
        return np.asarray(X, dtype=float) @ self.R.T + self.t

    def project(self, X: np.ndarray, distort: bool = True) -> np.ndarray:
        """Project world points to pixels.

        Parameters
        ----------
        X : (..., 3) float, metres
        distort : bool
            Apply the lens distortion (``False`` gives undistorted pixels, as ``P`` does).

        Returns
        -------
        (..., 2) float64, px. Points at or behind the camera plane come out NaN.
        """
        Xc = self.to_camera(X)
        z = Xc[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = Xc[..., :2] / np.where(z > 1e-9, z, np.nan)[..., None]
        if distort and self.has_distortion:
            xy = self._distort(xy)
        return xy @ self.K[:2, :2].T + self.K[:2, 2]

    def _distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised undistorted coordinates to normalised distorted ones (OpenCV models)."""
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        d = self.dist
        if self.fisheye:
            r = np.sqrt(r2)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.where(r > 1e-12, theta_d / r, 1.0)
            return xy * s[..., None]
        k = np.zeros(8)
        k[: d.size] = d
        k1, k2, p1, p2, k3, k4, k5, k6 = k
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def normalize(self, uv: np.ndarray) -> np.ndarray:
        """Pixels to undistorted normalised image coordinates ``(x/z, y/z)``.

        Parameters
        ----------
        uv : (..., 2) float, px; NaN rows stay NaN.

        Returns
        -------
        (..., 2) float64
        """
        uv = np.asarray(uv, dtype=float)
        shape = uv.shape
        flat = uv.reshape(-1, 2)
        out = np.full_like(flat, np.nan)
        ok = np.all(np.isfinite(flat), axis=1)
        if np.any(ok):
            # Distorted normalised coordinates first, so that a skewed K is handled exactly
            # (OpenCV's point functions ignore K[0, 1]).
            out[ok] = self._undistort_normalised((flat[ok] - self.K[:2, 2]) @ self._pixel_to_normalised)
        return out.reshape(shape)

    def _undistort_normalised(self, xd: np.ndarray) -> np.ndarray:
        """(M, 2) distorted normalised coordinates (finite) to undistorted ones."""
        if not self.has_distortion:
            return xd
        import cv2

        pts = np.ascontiguousarray(xd).reshape(-1, 1, 2)
        undistort = cv2.fisheye.undistortPoints if self.fisheye else cv2.undistortPoints
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, *_UNDISTORT_STOP)
        return undistort(pts, np.eye(3), self.dist, criteria=criteria).reshape(-1, 2)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) distorted pixels to undistorted pixels of the same ``K``."""
        if not self.has_distortion:
            return np.array(uv, dtype=float)
        xy = self.normalize(uv)
        return xy @ self.K[:2, :2].T + self.K[:2, 2]

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit directions, world frame, of the rays through pixels ``uv`` (..., 2) -> (..., 3).

        The rays start at :attr:`center`. NaN pixels give NaN directions.
        """
        xy = self.normalize(uv)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1) @ self.R
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def in_front(self, X: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...,) bool: points with positive depth."""
        return self.to_camera(X)[..., 2] > 0

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """(..., 2) -> (...,) bool: pixels inside the image (always True when the size is unknown)."""
        uv = np.asarray(uv, dtype=float)
        w, h = self.size
        if w == 0 or h == 0:
            return np.all(np.isfinite(uv), axis=-1)
        return (
            (uv[..., 0] >= -margin_px) & (uv[..., 0] <= w - 1 + margin_px)
            & (uv[..., 1] >= -margin_px) & (uv[..., 1] <= h - 1 + margin_px)
        )

    def same_calibration(self, other: "Camera") -> bool:
        """Whether ``other`` is this camera as calibrated: projection, distortion model and
        coefficients, and time offset (its name and image size aside)."""
        return bool(np.allclose(self.P, other.P, rtol=1e-9, atol=1e-12) and self.dist.shape == other.dist.shape
                    and np.allclose(self.dist, other.dist, rtol=1e-9, atol=1e-12) and self.fisheye == other.fisheye
                    and self.time_offset_frames == other.time_offset_frames)

    def with_pose(self, R: np.ndarray, t: np.ndarray) -> "Camera":
        """The same intrinsics with another camera-from-world pose."""
        return Camera(self.name, self.K, R, t, self.dist, self.size, self.fisheye, self.time_offset_frames)

    def __repr__(self) -> str:
        return f"Camera({self.name!r}, f={self.focal_px:.1f}px, size={self.size}, center={np.round(self.center, 3).tolist()})"


def _rq(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RQ decomposition of a 3x3 matrix: ``M = K R`` with K upper triangular, R orthogonal."""
    flip = np.flipud(np.eye(3))
    q, r = np.linalg.qr((flip @ M).T)
    K = flip @ r.T @ flip
    R = flip @ q.T
    return K, R


class Rig(Sequence[Camera]):
    """An ordered set of uniquely named cameras.

    Parameters
    ----------
    cameras : iterable of Camera

    Raises
    ------
    ValueError
        If the rig is empty or two cameras share a name.
    """

    def __init__(self, cameras: Iterable[Camera]):
        self._cameras = tuple(cameras)
        if not self._cameras:
            raise ValueError("a rig needs at least one camera")
        names = [c.name for c in self._cameras]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"camera names must be unique; repeated: {dupes}")
        self._index = {n: i for i, n in enumerate(names)}

    def __len__(self) -> int:
        return len(self._cameras)

    def __getitem__(self, key):  # type: ignore[override]
        if isinstance(key, str):
            try:
                return self._cameras[self._index[key]]
            except KeyError:
                raise KeyError(f"no camera named {key!r}; cameras: {self.names}") from None
        if isinstance(key, slice):
            return Rig(self._cameras[key])
        return self._cameras[key]

    def __iter__(self) -> Iterator[Camera]:
        return iter(self._cameras)

    def __repr__(self) -> str:
        return f"Rig({list(self.names)})"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self._cameras)

    def index(self, name: str) -> int:  # type: ignore[override]
        return self._index[name]

    def subset(self, names: Iterable[str]) -> "Rig":
        """The cameras with these names, in the given order."""
        return Rig(self[n] for n in names)

    @cached_property
    def centers(self) -> np.ndarray:
        """(C, 3) float64, metres: camera centres."""
        return np.stack([c.center for c in self._cameras])

    @cached_property
    def projections(self) -> np.ndarray:
        """(C, 3, 4) float64: projection matrices of the undistorted images."""
        return np.stack([c.P for c in self._cameras])

    @cached_property
    def rotations(self) -> np.ndarray:
        """(C, 3, 3) float64: camera-from-world rotations."""
        return np.stack([c.R for c in self._cameras])

    @cached_property
    def translations(self) -> np.ndarray:
        """(C, 3) float64, metres."""
        return np.stack([c.t for c in self._cameras])

    @cached_property
    def focal_px(self) -> np.ndarray:
        """(C,) float64: mean focal length of each camera, px."""
        return np.array([c.focal_px for c in self._cameras])

    @cached_property
    def principal_points(self) -> np.ndarray:
        """(C, 2) float64, ``K[:2, 2]`` of each camera, px."""
        return np.stack([c.K[:2, 2] for c in self._cameras])

    @cached_property
    def intrinsics_2x2(self) -> np.ndarray:
        """(C, 2, 2) float64, ``K[:2, :2]`` of each camera (focal lengths and skew), px."""
        return np.stack([c.K[:2, :2] for c in self._cameras])

    @cached_property
    def _pixel_to_normalised(self) -> np.ndarray:
        """(C, 2, 2) float64, :attr:`Camera._pixel_to_normalised` of each camera."""
        return np.stack([c._pixel_to_normalised for c in self._cameras])

    @cached_property
    def _distorted(self) -> tuple[int, ...]:
        """Indices of the cameras with lens distortion."""
        return tuple(i for i, c in enumerate(self._cameras) if c.has_distortion)

    def normalize(self, uv: np.ndarray, cam: np.ndarray) -> np.ndarray:
        """:meth:`Camera.normalize` of the points of many cameras at once.

        Parameters
        ----------
        uv : (N, ..., 2) float64, px; NaN rows stay NaN.
        cam : (N,) int, the camera (index into the rig) of each row of ``uv``.

        Returns
        -------
        (N, ..., 2) float64, undistorted normalised coordinates, the same values as the cameras'
        own :meth:`Camera.normalize`.
        """
        uv = np.asarray(uv, dtype=float)
        cam = np.asarray(cam, dtype=np.intp)
        flat = uv.reshape(len(uv), int(np.prod(uv.shape[1:-1], dtype=np.intp)), 2)
        with np.errstate(invalid="ignore"):  # inf * 0 in a row that becomes NaN below
            xy = np.matmul(flat - self.principal_points[cam][:, None], self._pixel_to_normalised[cam]).reshape(uv.shape)
        xy[~np.all(np.isfinite(uv), axis=-1)] = np.nan  # a point with any non-finite coordinate: NaN, as per camera
        for c in self._distorted:
            rows = cam == c
            if not rows.any():
                continue
            sub = xy[rows].reshape(-1, 2)
            ok = np.all(np.isfinite(sub), axis=1)
            if ok.any():
                sub[ok] = self._cameras[c]._undistort_normalised(sub[ok])
            xy[rows] = sub.reshape(xy[rows].shape)
        return xy

    def project(self, X: np.ndarray, distort: bool = True) -> np.ndarray:
        """(..., 3) world points to (C, ..., 2) pixels in every camera (NaN behind a camera)."""
        return np.stack([c.project(X, distort=distort) for c in self._cameras])
