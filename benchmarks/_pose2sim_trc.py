"""A reader for the ``.trc`` files Pose2Sim's triangulation writes (``pose-3d/*_P<n>_<a>-<b>.trc``).

One file per person. Header: five lines (the fourth names the markers, three columns each); then
one row per frame: ``Frame#``, ``Time``, and X Y Z per marker, metres, in OpenSim's Y-up frame.
Pose2Sim turns its Z-up world into that frame by taking each marker's (Y, Z, X) as (X, Y, Z)
(``common.zup2yup``), so the world point is ``(Z_trc, X_trc, Y_trc)``. Pose2Sim fills gaps it does
not interpolate with the last valid value, and writes 0 where a marker never had one: a point at
exactly (0, 0, 0) is read as missing.

Pose2Sim's BODY_25 model has 21 markers (no eyes or ears); their names are skeletrack's body25
names except ``CHip`` (skeletrack's ``MidHip``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ALIASES = {"CHip": "MidHip"}


def read_trc(path, joint_names) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """One Pose2Sim ``.trc`` file in the world frame, in skeletrack's joint order.

    Parameters
    ----------
    path : path-like
    joint_names : sequence of str
        The skeleton's joints (``Skeleton.joints``), the order of the output's second axis.

    Returns
    -------
    frames : (T,) int64, frame numbers (``Frame#``)
    points : (T, J, 3) float64, metres, world frame (Z up); NaN for joints the file lacks and for
        points at exactly (0, 0, 0)
    markers : the file's marker names

    Raises
    ------
    ValueError
        A marker name the skeleton does not have, or a row of the wrong length.
    """
    lines = Path(path).read_text().splitlines()
    if len(lines) < 5 or not lines[3].startswith("Frame#"):
        raise ValueError(f"{path}: not a .trc file (no 'Frame#' header line)")
    markers = [m for m in lines[3].split("\t")[2:] if m.strip()]
    index = {name: j for j, name in enumerate(joint_names)}
    cols = []
    for m in markers:
        name = ALIASES.get(m, m)
        if name not in index:
            raise ValueError(f"{path}: marker {m!r} is not a joint of the skeleton ({', '.join(joint_names)})")
        cols.append(index[name])
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    M = len(markers)
    frames = np.zeros(len(rows), dtype=np.int64)
    points = np.full((len(rows), len(joint_names), 3), np.nan)
    for t, row in enumerate(rows):
        values = [v for v in row if v != ""]
        if len(values) != 2 + 3 * M:
            raise ValueError(f"{path}: row {t + 6} has {len(values)} values; expected {2 + 3 * M}")
        frames[t] = int(float(values[0]))
        xyz = np.array(values[2:], dtype=float).reshape(M, 3)
        world = xyz[:, [2, 0, 1]]  # inverse of zup2yup: (X, Y, Z)_world = (Z, X, Y)_trc
        world[np.all(world == 0.0, axis=1)] = np.nan
        points[t, cols] = world
    return frames, points, markers


def read_pose3d(folder, joint_names) -> dict[int, np.ndarray]:
    """Every person of a ``pose-3d`` folder, per frame: frame -> (K, J, 3) float64, metres.

    Files are taken in person order (``_P0``, ``_P1``...); a frame lists the people whose file
    covers it.
    """
    files = sorted(Path(folder).glob("*.trc"), key=_person_number)
    by_frame: dict[int, list[np.ndarray]] = {}
    for f in files:
        frames, points, _ = read_trc(f, joint_names)
        for fr, pts in zip(frames.tolist(), points):
            by_frame.setdefault(fr, []).append(pts)
    return {fr: np.stack(v) for fr, v in by_frame.items()}


def _person_number(path: Path) -> int:
    m = re.search(r"_P(\d+)_", path.name)
    return int(m.group(1)) if m else 1 << 30
