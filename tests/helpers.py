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
