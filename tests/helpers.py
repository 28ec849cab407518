"""Small hand-built scenes for unit tests (the synthetic package covers realistic ones)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from skeletrack.camera import Camera, Rig


def look_at(name: str, position, target=(0.0, 0.0, 1.0), f: float = 1000.0, size=(1920, 1080)) -> Camera:
    """A pinhole camera at ``position`` looking at ``target`` with the image's y axis down."""
    position = np.asarray(position, dtype=float)
    z = np.asarray(target, dtype=float) - position
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1.0]])
    return Camera(name, K, R, -R @ position, size=size)


def ring_rig(n: int = 5, radius: float = 5.0, height: float = 2.0) -> Rig:
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return Rig(look_at(f"cam{i:02d}", (radius * np.cos(a), radius * np.sin(a), height)) for i, a in enumerate(angles))


def place(points: np.ndarray, x: float, y: float, heading: float) -> np.ndarray:
    """Rotate a (J, 3) body about z by ``heading`` and move it to (x, y)."""
    c, s = np.cos(heading), np.sin(heading)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return points @ R.T + np.array([x, y, 0.0])


def project_all(rig: Rig, people: list[np.ndarray], rng=None, noise_px: float = 0.0) -> list[np.ndarray]:
    """Per camera (P, J, 3) keypoints (x, y, conf=1) of every person, in person order."""
    rng = np.random.default_rng(rng)
    out = []
    for cam in rig:
        kp = []
        for X in people:
            uv = cam.project(X)
            uv = uv + rng.normal(scale=noise_px, size=uv.shape) if noise_px else uv
            kp.append(np.concatenate([uv, np.ones((len(X), 1))], axis=1))
        out.append(np.stack(kp))
    return out


def data_dir() -> Path | None:
    """The shared evaluation data, or None when absent (tests then skip)."""
    path = Path(os.environ.get("SKELETRACK_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    return path if path.is_dir() else None


# ----- NumPy transcriptions of the kernels' geometry, written independently of them ------------
# The kernels (skeletrack._kernels) hold the only copy of these formulas in the library; the
# tests check them against these plain statements.

def ref_ray_ray(o1, d1, o2, d2):
    """Eq. 1, half-line rays: the common perpendicular when both feet are in front of their
    cameras, else the nearer of the two boundary distances (one parameter at 0)."""
    w0 = o1 - o2
    b = np.sum(d1 * d2, axis=-1)
    d = np.sum(d1 * w0, axis=-1)
    e = np.sum(d2 * w0, axis=-1)
    denom = 1.0 - b * b
    parallel = denom < 1e-12
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(parallel, 0.0, (b * e - d) / np.where(parallel, 1.0, denom))
        t = np.where(parallel, e, (e - b * d) / np.where(parallel, 1.0, denom))
    free = np.linalg.norm(w0 + s[..., None] * d1 - t[..., None] * d2, axis=-1)
    at_s0 = np.linalg.norm(w0 - np.maximum(e, 0.0)[..., None] * d2, axis=-1)
    at_t0 = np.linalg.norm(w0 + np.maximum(-d, 0.0)[..., None] * d1, axis=-1)
    return np.where((s >= 0) & (t >= 0), free, np.minimum(at_s0, at_t0))


def ref_point_ray(X, o, d):
    """Eq. 2, half-line ray: ``sqrt(|v|^2 - s^2)`` in front of the camera (s = v.d > 0), ``|v|``
    behind, v = X - o."""
    v = X - o
    s = np.sum(v * d, axis=-1)
    return np.sqrt(np.maximum(np.sum(v * v, axis=-1) - np.where(s > 0, s * s, 0.0), 0.0))


def ref_ray_distance(X, o, d):
    """Eq. 2 as the residual vector: ``|v - max(v.d, 0) d|``."""
    v = X - o
    s = np.maximum(np.sum(v * d, axis=-1), 0.0)
    return np.linalg.norm(v - s[..., None] * d, axis=-1)


def ref_midpoints(o1, d1, o2, d2):
    """Midpoints of the common perpendiculars of line pairs, (..., 3); NaN when parallel."""
    w0 = o1 - o2
    b = np.sum(d1 * d2, axis=-1)
    d = np.sum(d1 * w0, axis=-1)
    e = np.sum(d2 * w0, axis=-1)
    denom = 1.0 - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(denom > 1e-12, 1.0 / denom, np.nan)
    s = (b * e - d) * inv
    t = (e - b * d) * inv
    return 0.5 * (o1 + s[..., None] * d1 + o2 + t[..., None] * d2)


def ref_pose_cost(joint_costs, cap_m=None, agree_m=None):
    """Eq. 4: (cost, shared, agree) over the last axis, NaN = not shared."""
    ok = np.isfinite(joint_costs)
    shared = ok.sum(axis=-1)
    c = np.where(ok, joint_costs, 0.0)
    agree = shared if agree_m is None else (ok & (c < agree_m)).sum(axis=-1)
    if cap_m is not None:
        c = np.minimum(c, cap_m)
    cost = np.divide(c.sum(axis=-1), shared, out=np.full(shared.shape, np.inf), where=shared > 0)
    return cost, shared, agree


def ref_triangulate_rays(centers, dirs, w, focal_px=1.0, iterations=2):
    """Weighted least-squares ray intersection reweighted by depth to pixels, in NumPy."""
    seen = np.isfinite(w) & (w > 0)
    w = np.where(seen, w, 0.0)
    dirs = np.where(seen[..., None], dirs, 0.0)
    centers = np.broadcast_to(centers, dirs.shape)
    f2 = np.asarray(focal_px, dtype=float) ** 2
    weight = w * f2
    off = centers - dirs * np.sum(dirs * centers, axis=-1, keepdims=True)
    eye = np.eye(3)
    enough = seen.sum(axis=-1) >= 2
    X = None
    for it in range(iterations + 1):
        M = weight.sum(axis=-1)[..., None, None] * eye - np.swapaxes(dirs * weight[..., None], -1, -2) @ dirs
        b = np.sum(off * weight[..., None], axis=-2)
        det = np.linalg.det(M)
        ok = enough & (np.abs(det) > 1e-12 * np.abs(M).max(axis=(-2, -1)) ** 3)
        X = np.linalg.solve(np.where(ok[..., None, None], M, eye), b[..., None])[..., 0]
        X[~ok] = np.nan
        if it == iterations:
            break
        depth = np.sum((X[..., None, :] - centers) * dirs, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            weight = np.where(depth > 1e-6, w * f2 / (depth * depth), 0.0)
        weight = np.where(np.isfinite(weight), weight, 0.0)
    return np.where(enough[..., None], X, np.nan)
