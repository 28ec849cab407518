"""OpenSim marker files.

``.trc`` (one file per track, :func:`write_trc`), as OpenSim's ``TRCFileAdapter`` reads and
writes it and as Pose2Sim writes it, tab-separated::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    30        30          120        25          m      30            412                 120
    Frame#  Time  Nose      Neck ...                    # each name followed by three tabs
            X1  Y1  Z1  X2  Y2  Z2 ...
    <empty line>
    1  13.733333333  0.101234  1.619876  2.345678 ...  # every field followed by a tab

- rows cover the track's first to last frame, one per frame; ``Frame#`` counts from 1 and
  ``Time`` is the input frame number / fps; ``OrigDataStartFrame`` is the first row's input frame;
- a missing joint is three empty fields (OpenSim reads them as NaN and IK skips the marker in
  that frame). Every field ends with a tab, as OpenSim's own writer does: OpenSim's tokenizer
  drops a trailing empty field, so a row ending in a missing marker would otherwise be short;
- axes: OpenSim's ground is y up, so by default points are rotated from the z-up world as
  Pose2Sim's ``zup2yup`` does: ``(X, Y, Z)_trc = (y, z, x)_world`` (:data:`TRC_FROM_WORLD`, a
  proper rotation of 120 degrees about (1, 1, 1));
- marker names: the skeleton's joints, renamed where Pose2Sim's OpenSim models name them
  differently (:data:`POSE2SIM_MARKERS`: body25 ``MidHip`` -> ``CHip``; body25b ``UpperNeck`` ->
  ``Neck``, ``HeadTop`` -> ``Head``; halpe26 ``MidHip`` -> ``Hip``, ``HeadTop`` -> ``Head``), so
  that Pose2Sim's scaling and IK setups find them; joints their models lack are extra markers,
  which OpenSim ignores.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ...errors import InputError
from ...skeleton import Skeleton, get_skeleton
from ...structures import Reconstruction, Track, check_fps
from .._util import atomic_file, read_text
from .common import _DECIMALS, _TIME_DECIMALS, _check_track, _fmt

__all__ = ["TRC_FROM_WORLD", "POSE2SIM_MARKERS", "TrcData", "write_trc", "write_trc_files", "read_trc"]

logger = logging.getLogger(__name__)

#: (3, 3) rotation from the z-up world to OpenSim's y-up frame: ``x_trc = TRC_FROM_WORLD @ x_world``,
#: i.e. (X, Y, Z) = (y, z, x), Pose2Sim's ``zup2yup``.
TRC_FROM_WORLD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

#: Joints that Pose2Sim's skeletons (and so its OpenSim marker sets) name differently, per layout.
POSE2SIM_MARKERS: dict[str, dict[str, str]] = {
    "body25": {"MidHip": "CHip"},
    "body25b": {"UpperNeck": "Neck", "HeadTop": "Head"},
    "halpe26": {"MidHip": "Hip", "HeadTop": "Head"},
}

_TRC_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
             "OrigDataStartFrame", "OrigNumFrames")


def _rate_str(fps: float) -> str:
    return str(int(fps)) if float(fps).is_integer() else repr(float(fps))


@dataclass(frozen=True)
class TrcData:
    """The content of a ``.trc`` file, in the file's frame and units.

    Attributes
    ----------
    markers : tuple of str
    frame_numbers : (N,) int64, the ``Frame#`` column.
    times : (N,) float64, seconds.
    points : (N, M, 3) float64, NaN for empty fields.
    rate : float, ``DataRate``.
    units : str
    orig_start_frame : int, ``OrigDataStartFrame``.
    name : str, the file name on the first line.
    """

    markers: tuple[str, ...]
    frame_numbers: np.ndarray
    times: np.ndarray
    points: np.ndarray
    rate: float
    units: str
    orig_start_frame: int
    name: str


def _marker_names(skeleton: Skeleton, marker_names: str | Mapping[str, str]) -> list[str]:
    if isinstance(marker_names, str):
        if marker_names == "pose2sim":
            rename = POSE2SIM_MARKERS.get(skeleton.name, {})
        elif marker_names == "joints":
            rename = {}
        else:
            raise ValueError(f"marker_names must be 'pose2sim', 'joints' or a mapping; got {marker_names!r}")
    else:
        rename = dict(marker_names)
    names = [rename.get(j, j) for j in skeleton.joints]
    if len(set(names)) != len(names):
        raise ValueError(f"marker names must be unique; got {names}")
    bad = [n for n in names if not n or any(c.isspace() for c in n)]
    if bad:
        raise ValueError(f"marker names must be non-empty without whitespace (TRC is tab-separated); got {bad}")
    return names


def write_trc(
    track: Track,
    skeleton: Skeleton | str,
    path: str | os.PathLike,
    fps: float,
    *,
    marker_names: str | Mapping[str, str] = "pose2sim",
    y_up: bool = True,
    decimals: int = _DECIMALS,
) -> Path:
    """Write one track as an OpenSim marker file (``.trc``; layout in the module docstring).

    Parameters
    ----------
    track : Track
        ``frames (T,)`` input frame numbers, ``points (T, J, 3)`` metres, NaN where missing.
    skeleton : Skeleton or str
        The layout of ``track.points``.
    path : path-like
    fps : float
        Frame rate, Hz (``DataRate``; ``Time = frame / fps``).
    marker_names : "pose2sim", "joints" or mapping
        Pose2Sim's marker names (default, :data:`POSE2SIM_MARKERS`), the joint names unchanged,
        or a ``{joint: marker}`` mapping.
    y_up : bool
        Rotate into OpenSim's y-up frame with :data:`TRC_FROM_WORLD` (default); False keeps the
        world frame.
    decimals : int
        Decimals of the coordinates (6: micrometres).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps None, <= 0 or not finite; a track without frames; points not ``(T, J, 3)``;
        frames not increasing; bad marker names.

    Example
    -------
    >>> write_trc(rec.tracks[0], rec.skeleton, "pose-3d/walk_track0.trc", fps=30)  # doctest: +SKIP
    """
    fps = check_fps(fps, required=True)
    sk = get_skeleton(skeleton)
    frames, points = _check_track(track, sk.num_joints)
    if not len(frames):
        raise ValueError(f"track {track.id} has no frame to write")
    names = _marker_names(sk, marker_names)
    path = Path(path)
    first, last = int(frames[0]), int(frames[-1])
    n_rows, M = last - first + 1, len(names)
    grid = np.full((n_rows, M, 3), np.nan)
    grid[frames - first] = points @ TRC_FROM_WORLD.T if y_up else points
    header = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "\t".join(_TRC_KEYS),
        "\t".join([_rate_str(fps), _rate_str(fps), str(n_rows), str(M), "m", _rate_str(fps), str(first), str(n_rows)]),
        "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in names),
        "\t\t" + "".join(f"X{i}\tY{i}\tZ{i}\t" for i in range(1, M + 1)),
        "",
    ]
    with atomic_file(path) as f:
        f.write("\n".join(header) + "\n")
        for r in range(n_rows):
            time = f"{(first + r) / fps:.{_TIME_DECIMALS}f}"
            f.write(f"{r + 1}\t{time}\t" + "".join(v + "\t" for v in _fmt(grid[r].reshape(-1), decimals)) + "\n")
    return path


def write_trc_files(
    rec: Reconstruction,
    folder: str | os.PathLike,
    fps: float,
    *,
    stem: str = "skeletrack",
    marker_names: str | Mapping[str, str] = "pose2sim",
    y_up: bool = True,
) -> list[Path]:
    """One ``.trc`` per track, ``<folder>/<stem>_track<id>.trc``.

    Tracks without any triangulated point are skipped (logged).

    Returns
    -------
    list of Path
        The files written, tracks by ascending id.

    Raises
    ------
    ValueError
        As :func:`write_trc`.
    """
    fps = check_fps(fps, required=True)
    folder = Path(folder)
    return _write_track_trcs(rec, lambda t: folder / f"{stem}_track{int(t.id)}.trc", fps,
                             marker_names=marker_names, y_up=y_up)


def _write_track_trcs(rec: Reconstruction, path_of, fps: float, order=None, **kwargs) -> list[Path]:
    """One :func:`write_trc` per track with a triangulated point, to ``path_of(track)``: by ascending id,
    or by the track ids of ``order``."""
    written = []
    by_id = {int(t.id): t for t in rec.tracks}
    tracks = sorted(rec.tracks, key=lambda t: int(t.id)) if order is None else [by_id[i] for i in order]
    for track in tracks:
        if not np.any(np.isfinite(np.asarray(track.points, dtype=float))):
            logger.info("track %d has no triangulated point; no .trc written", track.id)
            continue
        written.append(write_trc(track, rec.skeleton, path_of(track), fps, **kwargs))
    return written


def read_trc(path: str | os.PathLike) -> TrcData:
    """Read a ``.trc`` file (the layout :func:`write_trc` writes, and OpenSim's).

    Raises
    ------
    InputError
        Naming the file: a header other than OpenSim's, counts that disagree, non-numeric values.
    """
    path = Path(path)
    lines = read_text(path).split("\n")
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputError("not a TRC file: the first line must start with 'PathFileType'", path)
    first = lines[0].split("\t")
    keys = [k for k in lines[1].strip().split("\t") if k]
    values = [v for v in lines[2].strip().split("\t") if v]
    if tuple(keys) != _TRC_KEYS or len(values) != len(keys):
        raise InputError(f"TRC header must be {' '.join(_TRC_KEYS)} and as many values; got {keys} {values}", path)
    meta = dict(zip(keys, values))
    try:
        rate, n_frames, n_markers = float(meta["DataRate"]), int(meta["NumFrames"]), int(meta["NumMarkers"])
        start = int(meta["OrigDataStartFrame"])
    except ValueError:
        raise InputError(f"TRC header values must be numbers; got {values}", path) from None
    labels = [c for c in lines[3].strip().split("\t") if c]
    if labels[:2] != ["Frame#", "Time"] or len(labels) != n_markers + 2:
        raise InputError(f"the marker line must be Frame#, Time and {n_markers} names; got {len(labels)} labels", path)
    markers = tuple(labels[2:])
    rows = [ln for ln in lines[5:] if ln.strip()]
    if len(rows) != n_frames:
        raise InputError(f"NumFrames is {n_frames} but the file has {len(rows)} rows", path)
    width = 2 + 3 * n_markers
    frame_numbers = np.zeros(n_frames, dtype=np.int64)
    times = np.zeros(n_frames)
    points = np.full((n_frames, n_markers * 3), np.nan)
    for r, row in enumerate(rows):
        fields = row.rstrip("\r").split("\t")
        if len(fields) == width + 1 and fields[-1] == "":
            fields.pop()  # the trailing tab
        if len(fields) != width:
            raise InputError(f"row {r + 1} has {len(fields)} fields; expected {width}", path)
        try:
            frame_numbers[r] = int(fields[0])
            times[r] = float(fields[1])
            points[r] = [float(v) if v.strip() else np.nan for v in fields[2:]]
        except ValueError:
            raise InputError(f"row {r + 1} holds a non-number", path) from None
    return TrcData(markers, frame_numbers, times, points.reshape(n_frames, n_markers, 3), rate,
                   meta["Units"], start, first[3] if len(first) > 3 else "")
