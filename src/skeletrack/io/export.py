"""Outputs for other tools: OpenSim ``.trc``, ``.c3d``, long-format ``.csv`` and ``.npz`` arrays.

Every file is written atomically (a temporary file in the same folder, then ``os.replace``): an
interrupted run leaves the old file or none. Coordinates are the reconstruction's, metres in the
calibration's world frame (z up), except where a format says otherwise below. Time is
``frame / fps`` with the input's frame numbers everywhere, so the files of one run agree.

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

``.c3d`` (:func:`write_c3d`, through ezc3d): every track's joints as points labelled
``track{id}_{joint}`` (tracks by ascending id, joints in skeleton order), millimetres
(``POINT:UNITS = "mm"``, float storage, ``POINT:SCALE = -1``), world frame unrotated
(``POINT:X_SCREEN = "+X"``, ``POINT:Y_SCREEN = "+Z"``: z up), ``POINT:RATE`` = fps. Frames run
from the first to the last frame of the reconstruction without gaps; C3D numbers frames from 1,
so input frame ``f`` is C3D frame ``f + 1`` (time ``f / fps`` as in the other files). A joint that
is missing, or a track absent at a frame, is invalid: residual -1 (coordinates NaN). More than
255 points are written as C3D's ``POINT:LABELS2``... continuation parameters.

``.csv`` (:func:`write_csv`): long format, one row per (frame, track, joint) where the track
exists, ``frame,time,track,joint,x,y,z`` (``time`` only when fps is given), empty ``x,y,z`` for a
missing joint; rows by frame, then track id, then joint order.

``.npz`` (:func:`write_npz`): arrays ``frames (F,) int64``, ``track_ids (K,) int64``,
``points (F, K, J, 3) float64`` metres (NaN where a joint is missing or the track absent),
``present (F, K) bool``, ``joints (J,) str``, ``fps`` (NaN when unknown), ``skeleton``, ``units``
(``"m"``), ``schema`` (``"skeletrack.points/1"``); loadable with ``np.load`` without pickles.

Pose2Sim projects (:func:`write_pose2sim_outputs`): the ``.trc`` files go to
``PROJECT_DIR/pose-3d/<project>_P<id>_<first>-<last>.trc``, Pose2Sim's multi-person naming
(``<project>`` the folder's name, ``<id>`` the track id, ``<first>-<last>`` its first and last
input frame), where Pose2Sim's filtering, marker augmentation and kinematics look for them.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..skeleton import Skeleton, get_skeleton
from ..structures import Reconstruction, Track, check_fps
from ._util import atomic_file, atomic_path, atomic_write_bytes, read_text

__all__ = [
    "TRC_FROM_WORLD",
    "POSE2SIM_MARKERS",
    "PointTable",
    "TrcData",
    "C3dData",
    "point_table",
    "atomic_write_bytes",
    "write_trc",
    "write_trc_files",
    "read_trc",
    "write_c3d",
    "read_c3d",
    "write_csv",
    "CsvStream",
    "read_csv",
    "write_npz",
    "read_npz",
    "write_pose2sim_outputs",
]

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
_NPZ_SCHEMA = "skeletrack.points/1"
_DECIMALS = 6  # micrometres, as OUT.json
_TIME_DECIMALS = 9
_C3D_FIRST_FRAME_MAX = 65534  # the header's first frame is a 16-bit, 1-based number
_C3D_EXTRA = 'pip install "skeletrack[c3d]"'


# ----- shared helpers ---------------------------------------------------------------------------

def _rate_str(fps: float) -> str:
    return str(int(fps)) if float(fps).is_integer() else repr(float(fps))


def _check_track(track: Track, num_joints: int) -> tuple[np.ndarray, np.ndarray]:
    frames = np.asarray(track.frames)
    points = np.asarray(track.points, dtype=float)
    if frames.ndim != 1 or (frames.size and frames.dtype.kind not in "iu"):
        raise ValueError(f"track {track.id}: frames must be (T,) integers; got {frames.dtype} {frames.shape}")
    if points.shape != (len(frames), num_joints, 3):
        raise ValueError(f"track {track.id}: points must be ({len(frames)}, {num_joints}, 3); got {points.shape}")
    if len(frames) > 1 and np.any(np.diff(frames) <= 0):
        raise ValueError(f"track {track.id}: frames must be strictly increasing")
    return frames.astype(np.int64), points


@dataclass(frozen=True)
class PointTable:
    """All tracks on one frame grid (what the ``.npz`` holds).

    Attributes
    ----------
    frames : (F,) int64, input frame numbers, ascending.
    track_ids : (K,) int64, ascending.
    joints : tuple of str, the J joint names.
    points : (F, K, J, 3) float64, metres; NaN where a joint is missing or the track absent.
    present : (F, K) bool, whether track k exists at frame t.
    fps : float or None
    skeleton : str or None, the layout's name.
    """

    frames: np.ndarray
    track_ids: np.ndarray
    joints: tuple[str, ...]
    points: np.ndarray
    present: np.ndarray
    fps: float | None = None
    skeleton: str | None = None


def point_table(rec: Reconstruction, fps: float | None = None) -> PointTable:
    """Every track of a reconstruction on the grid of its frames.

    Parameters
    ----------
    rec : Reconstruction
    fps : float, optional
        Stored in the table (``rec.fps`` when omitted).

    Returns
    -------
    PointTable
        Over the union of ``rec.frames`` and the tracks' frames; tracks by ascending id.

    Raises
    ------
    ValueError
        A track whose points are not ``(T, J, 3)``, whose frames are not increasing, or two
        tracks with the same id; a bad fps.
    """
    sk = rec.skeleton
    J = sk.num_joints
    tracks = sorted(rec.tracks, key=lambda t: int(t.id))
    ids = np.array([int(t.id) for t in tracks], dtype=np.int64)
    if len(np.unique(ids)) != len(ids):
        raise ValueError(f"track ids must be unique; got {ids.tolist()}")
    checked = [_check_track(t, J) for t in tracks]
    frames = np.unique(np.concatenate([np.asarray(rec.frames, dtype=np.int64)] + [f for f, _ in checked]))
    points = np.full((len(frames), len(tracks), J, 3), np.nan)
    present = np.zeros((len(frames), len(tracks)), dtype=bool)
    for k, (tf, tp) in enumerate(checked):
        rows = np.searchsorted(frames, tf)
        points[rows, k] = tp
        present[rows, k] = True
    fps = check_fps(fps if fps is not None else rec.fps, required=False)
    return PointTable(frames, ids, tuple(sk.joints), points, present, fps, sk.name)


# ----- TRC --------------------------------------------------------------------------------------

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


def _fmt(values: np.ndarray, decimals: int) -> list[str]:
    """Numbers as fixed-point text, NaN as an empty field."""
    return ["" if v != v else f"{v:.{decimals}f}" for v in values.tolist()]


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


def _write_track_trcs(rec: Reconstruction, path_of, fps: float, **kwargs) -> list[Path]:
    """One :func:`write_trc` per track with a triangulated point, by ascending id, to ``path_of(track)``."""
    written = []
    for track in sorted(rec.tracks, key=lambda t: int(t.id)):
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


def write_pose2sim_outputs(
    rec: Reconstruction,
    project_dir: str | os.PathLike,
    fps: float,
    *,
    marker_names: str | Mapping[str, str] = "pose2sim",
) -> list[Path]:
    """Write every track's ``.trc`` into a Pose2Sim project's ``pose-3d/`` folder.

    Files are named ``<project>_P<id>_<first>-<last>.trc`` (module docstring), y up, Pose2Sim's
    marker names. Other ``.trc`` files already in ``pose-3d/`` are left alone, with a warning:
    Pose2Sim's later steps read every ``.trc`` there.

    Parameters
    ----------
    rec : Reconstruction
    project_dir : path-like
        The project folder (holding ``calibration/`` and ``pose/``).
    fps : float
        Frame rate, Hz.

    Returns
    -------
    list of Path
        Tracks by ascending id (tracks without any point are skipped).

    Raises
    ------
    ValueError
        fps None, <= 0 or not finite; malformed tracks.

    Example
    -------
    >>> write_pose2sim_outputs(rec, "Demo_MultiPerson", fps=60)  # doctest: +SKIP
    [PosixPath('Demo_MultiPerson/pose-3d/Demo_MultiPerson_P0_0-99.trc'), ...]
    """
    fps = check_fps(fps, required=True)
    project = Path(project_dir)
    name = Path(os.path.realpath(project)).name
    out = project / "pose-3d"
    written = _write_track_trcs(rec, lambda t: out / f"{name}_P{int(t.id)}_{int(t.frames[0])}-{int(t.frames[-1])}.trc",
                                fps, marker_names=marker_names)
    others = sorted(set(out.glob("*.trc")) - set(written)) if out.is_dir() else []
    if others:
        logger.warning("%s also holds %d other .trc files (%s...), which Pose2Sim's next steps will read too",
                       out, len(others), others[0].name)
    return written


# ----- C3D --------------------------------------------------------------------------------------

def _ezc3d():
    try:
        import ezc3d
    except ImportError:
        raise ImportError(f"C3D files need the ezc3d package: {_C3D_EXTRA}") from None
    return ezc3d


@dataclass(frozen=True)
class C3dData:
    """The points of a ``.c3d`` file.

    Attributes
    ----------
    labels : tuple of str, P point labels.
    frames : (F,) int64, input frame numbers (C3D frame number - 1).
    points : (F, P, 3) float64, metres; NaN where invalid (residual < 0).
    fps : float, ``POINT:RATE``.
    units : str, ``POINT:UNITS`` as stored.
    """

    labels: tuple[str, ...]
    frames: np.ndarray
    points: np.ndarray
    fps: float
    units: str


def write_c3d(rec: Reconstruction, path: str | os.PathLike, fps: float) -> Path:
    """Write every track's joints as C3D points (layout in the module docstring).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    fps : float
        Frame rate, Hz (``POINT:RATE``).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps None, <= 0 or not finite; no frame to write; malformed tracks.
    ImportError
        ezc3d is not installed (``pip install "skeletrack[c3d]"``).

    Example
    -------
    >>> write_c3d(rec, "out.c3d", fps=50)  # doctest: +SKIP
    """
    fps = check_fps(fps, required=True)
    ezc3d = _ezc3d()
    table = point_table(rec, fps)
    if not len(table.frames):
        raise ValueError("the reconstruction has no frame to write")
    first, last = int(table.frames[0]), int(table.frames[-1])
    n_frames = last - first + 1
    if n_frames > 2 * len(table.frames):
        logger.warning("C3D frames run without gaps from %d to %d: %d frames for %d with data",
                       first, last, n_frames, len(table.frames))
    K, J = len(table.track_ids), len(table.joints)
    labels = [f"track{int(k)}_{j}" for k in table.track_ids for j in table.joints]
    xyz = np.full((n_frames, K * J, 3), np.nan)
    xyz[table.frames - first] = table.points.reshape(len(table.frames), K * J, 3) * 1000.0  # m -> mm
    valid = np.all(np.isfinite(xyz), axis=2)  # (F, P)
    c3d = ezc3d.c3d()
    point = c3d["parameters"]["POINT"]
    point["RATE"]["value"] = [fps]
    point["LABELS"]["value"] = tuple(labels)
    point["UNITS"]["value"] = ["mm"]
    c3d.add_parameter("POINT", "X_SCREEN", "+X")
    c3d.add_parameter("POINT", "Y_SCREEN", "+Z")
    data = np.ones((4, K * J, n_frames))
    data[:3] = np.transpose(xyz, (2, 1, 0))
    residuals = np.where(valid.T, 0.0, -1.0)[None]  # 0: valid (computed), -1: invalid, C3D's convention
    c3d["data"]["points"] = data
    c3d["data"]["meta_points"] = {"residuals": residuals}
    if first > _C3D_FIRST_FRAME_MAX:
        logger.warning("first frame %d does not fit the C3D header (16 bits); C3D frames start at 1", first)
        first = 0
    c3d["header"]["points"]["first_frame"] = first  # ezc3d's 0-based first frame: C3D frame first + 1
    path = Path(path)
    with atomic_path(path, suffix=".tmp.c3d") as tmp:
        c3d.write(tmp)  # ezc3d writes to a path (it would append .c3d to any other suffix)
    return path


def read_c3d(path: str | os.PathLike) -> C3dData:
    """Read the points of a ``.c3d`` file (with ezc3d), in metres.

    Raises
    ------
    InputError
        The file is missing or ezc3d cannot read it; units other than mm or m.
    ImportError
        ezc3d is not installed.
    """
    ezc3d = _ezc3d()
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", path)
    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as e:  # ezc3d raises RuntimeError or IOError from C++ for malformed files
        raise InputError(f"not a readable C3D file ({e})", path) from None
    point = c3d["parameters"]["POINT"]
    labels: list[str] = list(point["LABELS"]["value"])
    i = 2
    while f"LABELS{i}" in point:
        labels.extend(point[f"LABELS{i}"]["value"])
        i += 1
    units = str(point["UNITS"]["value"][0]).strip() if len(point["UNITS"]["value"]) else "mm"
    scale = {"mm": 1e-3, "m": 1.0}.get(units)
    if scale is None:
        raise InputError(f"POINT:UNITS must be mm or m; got {units!r}", path)
    data = c3d["data"]["points"]  # (4, P, F)
    residuals = c3d["data"]["meta_points"]["residuals"][0]  # (P, F)
    pts = np.transpose(data[:3], (2, 1, 0)) * scale
    pts[(residuals < 0).T] = np.nan
    first = int(c3d["header"]["points"]["first_frame"])
    frames = np.arange(first, first + pts.shape[0], dtype=np.int64)
    return C3dData(tuple(labels[: pts.shape[1]]), frames, pts, float(point["RATE"]["value"][0]), units)


# ----- CSV and NPZ ------------------------------------------------------------------------------

def write_csv(
    rec: Reconstruction,
    path: str | os.PathLike,
    fps: float | None = None,
    *,
    decimals: int = _DECIMALS,
) -> Path:
    """Write every track as a long-format CSV: ``frame,time,track,joint,x,y,z`` (module docstring).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    fps : float, optional
        Frame rate, Hz; the ``time`` column (``frame / fps``) is written only when it is given.
    decimals : int
        Decimals of x, y, z (metres, world frame).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps <= 0 or not finite; malformed tracks.

    Example
    -------
    >>> write_csv(rec, "out.csv", fps=30)  # doctest: +SKIP
    """
    fps = check_fps(fps, required=False)
    table = point_table(rec, fps)
    with CsvStream(path, table.joints, fps, decimals=decimals) as out:
        for t, frame in enumerate(table.frames.tolist()):
            k = np.flatnonzero(table.present[t])
            out.write_frame(frame, table.track_ids[k], table.points[t, k])
    return Path(path)


class CsvStream:
    """The long-format CSV of :func:`write_csv`, written frame by frame (streaming runs).

    Rows go to a temporary file beside ``path``, moved onto it when the ``with`` block ends without
    an exception; an interrupted run leaves the previous file (or none), never a truncated one.

    Example
    -------
    >>> with CsvStream("out.csv", detections.skeleton.joints, fps=30) as out:  # doctest: +SKIP
    ...     for done in skeletrack.pipeline.stream(detections):
    ...         out.write_frame(done.frame, done.ids, done.points)
    """

    def __init__(self, path: str | os.PathLike, joints: Sequence[str], fps: float | None = None, *,
                 decimals: int = _DECIMALS):
        self.path = Path(path)
        self.joints = list(joints)
        self.fps = check_fps(fps, required=False)
        self.decimals = decimals
        self.rows = 0
        self._cm = None
        self._f = None

    def __enter__(self) -> "CsvStream":
        self._cm = atomic_file(self.path)
        self._f = self._cm.__enter__()
        self._f.write("frame,time,track,joint,x,y,z\n" if self.fps else "frame,track,joint,x,y,z\n")
        return self

    def write_frame(self, frame: int, ids: np.ndarray, points: np.ndarray) -> None:
        """One frame's skeletons: ``ids (K,)`` track ids, ``points (K, J, 3)`` metres (NaN: missing)."""
        ids = np.asarray(ids, dtype=np.int64)
        points = np.asarray(points, dtype=float)
        if points.shape != (len(ids), len(self.joints), 3):
            raise ValueError(f"frame {frame}: points must be ({len(ids)}, {len(self.joints)}, 3); got {points.shape}")
        lead = f"{frame},{frame / self.fps:.{_TIME_DECIMALS}f}," if self.fps else f"{frame},"
        for k in np.argsort(ids, kind="stable").tolist():
            values = _fmt(points[k].reshape(-1), self.decimals)
            self._f.write("".join(f"{lead}{int(ids[k])},{j},{values[3 * i]},{values[3 * i + 1]},{values[3 * i + 2]}\n"
                                  for i, j in enumerate(self.joints)))
            self.rows += len(self.joints)

    def __exit__(self, *exc) -> bool:
        return bool(self._cm.__exit__(*exc))


def read_csv(path: str | os.PathLike) -> PointTable:
    """Read a CSV written by :func:`write_csv` back into a :class:`PointTable`.

    ``fps`` is recovered from the ``time`` column when there is one (None otherwise); ``skeleton``
    is None.

    Raises
    ------
    InputError
        Another header, non-numeric values, a joint order that differs between rows.
    """
    path = Path(path)
    rows = list(csv.reader(io.StringIO(read_text(path))))
    header = rows[0] if rows else []
    if header not in (["frame", "time", "track", "joint", "x", "y", "z"], ["frame", "track", "joint", "x", "y", "z"]):
        raise InputError(f"expected the header frame,[time,]track,joint,x,y,z; got {','.join(header)}", path)
    has_time = "time" in header
    body = rows[1:]
    try:
        frame_col = np.array([int(r[0]) for r in body], dtype=np.int64)
        track_col = np.array([int(r[2 if has_time else 1]) for r in body], dtype=np.int64)
        xyz = np.array([[float(v) if v else np.nan for v in r[-3:]] for r in body]).reshape(-1, 3)
        times = np.array([float(r[1]) for r in body]) if has_time else None
    except (ValueError, IndexError):
        raise InputError("rows must hold integer frame and track, and numbers or empty x, y, z", path) from None
    joint_col = [r[3 if has_time else 2] for r in body]
    joints: list[str] = []
    for j in joint_col:
        if j in joints:
            break
        joints.append(j)
    J = len(joints)
    if J == 0 or len(body) % J or joint_col != joints * (len(body) // J):
        raise InputError("every (frame, track) must list the same joints in the same order", path)
    frames, ids = np.unique(frame_col), np.unique(track_col)
    points = np.full((len(frames), len(ids), J, 3), np.nan)
    present = np.zeros((len(frames), len(ids)), dtype=bool)
    t = np.searchsorted(frames, frame_col[::J])
    k = np.searchsorted(ids, track_col[::J])
    points[t, k] = xyz.reshape(-1, J, 3)
    present[t, k] = True
    fps = None
    if times is not None:
        ok = times > 0
        if np.any(ok):
            fps = float(np.median(frame_col[ok] / times[ok]))
    return PointTable(frames, ids, tuple(joints), points, present, fps, None)


def write_npz(rec: Reconstruction, path: str | os.PathLike, fps: float | None = None) -> Path:
    """Write every track as arrays in a compressed ``.npz`` (keys in the module docstring).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    fps : float, optional
        Frame rate, Hz (``rec.fps`` when omitted; stored as NaN when unknown).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps <= 0 or not finite; malformed tracks.

    Example
    -------
    >>> write_npz(rec, "out.npz", fps=30)  # doctest: +SKIP
    >>> np.load("out.npz")["points"].shape  # doctest: +SKIP
    (300, 4, 25, 3)
    """
    table = point_table(rec, check_fps(fps, required=False))
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        schema=np.array(_NPZ_SCHEMA),
        frames=table.frames,
        track_ids=table.track_ids,
        points=table.points,
        present=table.present,
        joints=np.array(table.joints, dtype=str),
        fps=np.float64(table.fps if table.fps is not None else np.nan),
        skeleton=np.array(table.skeleton or ""),
        units=np.array("m"),
    )
    return atomic_write_bytes(path, buf.getvalue())


def read_npz(path: str | os.PathLike) -> PointTable:
    """Read an ``.npz`` written by :func:`write_npz` (no pickles are loaded).

    Raises
    ------
    InputError
        Not an npz, another schema, missing arrays or inconsistent shapes.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            doc = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except (ValueError, OSError) as e:
        raise InputError(f"not a readable .npz file ({e})", path) from None
    if str(doc.get("schema", "")) != _NPZ_SCHEMA:
        raise InputError(f"schema must be {_NPZ_SCHEMA!r}; got {str(doc.get('schema'))!r}", path)
    missing = [k for k in ("frames", "track_ids", "points", "present", "joints", "fps") if k not in doc]
    if missing:
        raise InputError(f"missing arrays {missing}", path)
    frames, ids, points = doc["frames"], doc["track_ids"], doc["points"]
    joints = tuple(str(j) for j in doc["joints"].tolist())
    if points.shape != (len(frames), len(ids), len(joints), 3) or doc["present"].shape != points.shape[:2]:
        raise InputError(f"points {points.shape} and present {doc['present'].shape} do not fit frames "
                         f"{frames.shape}, track_ids {ids.shape}, joints ({len(joints)},)", path)
    fps = float(doc["fps"])
    return PointTable(frames.astype(np.int64), ids.astype(np.int64), joints, points.astype(float),
                      doc["present"].astype(bool), None if math.isnan(fps) else fps,
                      str(doc.get("skeleton", "")) or None)
