"""The reconstruction file, ``OUT.json`` (schema ``skeletrack.reconstruction/1``).

::

    { "schema": "skeletrack.reconstruction/1",
      "skeleton": {"name": "body25", "joints": [...], "bones": [[a, b], ...]},
      "units": "m", "cameras": [names, calibration order], "frames": [frame numbers processed],
      "tracks": [ {"id": 7, "frames": [f0, f1, ...],
                   "joints": [ [ [x, y, z] or null for each joint ], one list per frame ] } ],
      "assignments": [ {"frame": f, "camera": "cam_01", "detection": d, "track": 7 or null} ] }

``detection`` is the index of the pose in that camera's input for that frame; every input pose
appears once in ``assignments``. An assignment may also carry ``"swapped": ["arms", "legs"]``: the
left/right limb pairs that swap correction exchanged in that pose (absent when none). A run whose
calibration held time offsets (``time_offset_frames``) adds ``"time_offsets_frames": [d per
camera]``: its frames, tracks and assignments are in the first camera's timeline, and camera c's own
frame of an assignment is ``frame - d[c]``. Later versions add fields, never change these. Ground truth of
synthetic scenes is written in the same schema (tracks = people, ``track`` = the true person, null
for false positives), so that :func:`skeletrack.metrics` can compare two such files.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..structures import SWAP_BITS, Reconstruction, Track
from ._util import atomic_write_text, load_json, named_skeleton, short_repr

__all__ = ["SCHEMA", "reconstruction_to_dict", "write_reconstruction", "read_reconstruction"]

SCHEMA = "skeletrack.reconstruction/1"
_DECIMALS = 6  # micrometres: far below any pose estimate's accuracy, keeps files small


def _joints_json(points: np.ndarray) -> list:
    rounded = np.round(points, _DECIMALS)
    out = []
    for frame in rounded:
        ok = np.all(np.isfinite(frame), axis=1)
        out.append([p if k else None for p, k in zip(frame.tolist(), ok.tolist())])
    return out


def reconstruction_to_dict(rec: Reconstruction, extra: dict | None = None) -> dict:
    """The JSON document of a reconstruction (see the module docstring)."""
    sk = rec.skeleton
    cams = list(rec.cameras)
    a = rec.assignments
    assignments = [
        {"frame": int(f), "camera": cams[int(c)], "detection": int(d), "track": (int(t) if t >= 0 else None)}
        for f, c, d, t in a.tolist()
    ]
    names = {bit: name for name, bit in SWAP_BITS.items()}
    for i in np.flatnonzero(rec.swapped):
        assignments[i]["swapped"] = [names[b] for b in sorted(names) if int(rec.swapped[i]) & b]
    doc = {
        "schema": SCHEMA,
        "skeleton": {"name": sk.name, "joints": list(sk.joints), "bones": [list(b) for b in sk.bones]},
        "units": "m",
        "cameras": cams,
        "frames": [int(f) for f in rec.frames],
        "tracks": [
            {"id": int(t.id), "frames": [int(f) for f in t.frames], "joints": _joints_json(t.points)}
            for t in rec.tracks
        ],
        "assignments": assignments,
    }
    if rec.fps:
        doc["fps"] = float(rec.fps)
    if rec.time_offsets_frames is not None:
        doc["time_offsets_frames"] = [float(d) for d in rec.time_offsets_frames]
    if extra:
        doc.update(extra)
    return doc


def write_reconstruction(rec: Reconstruction, path: str | os.PathLike, extra: dict | None = None) -> Path:
    """Write ``OUT.json`` atomically (an interrupted run never leaves a truncated file).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    extra : dict, optional
        Further top-level fields (run summary, timings).
    """
    text = json.dumps(reconstruction_to_dict(rec, extra), separators=(",", ":"))
    return atomic_write_text(path, text)


def _need(doc: dict, key: str, kind, path, where: str = ""):
    if key not in doc:
        raise InputError(f"missing key {where}{key!r}", path)
    value = doc[key]
    if not isinstance(value, kind):
        raise InputError(f"{where}{key!r} must be a {getattr(kind, '__name__', kind)}; got {type(value).__name__}", path)
    return value


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and -2**63 <= v < 2**63


def _is_coordinate(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _int_list(doc: dict, key: str, path, where: str = "") -> list[int]:
    values = _need(doc, key, list, path, where)
    for v in values:
        if not _is_int(v):
            raise InputError(f"{where}{key!r} must list integer frame numbers; found {short_repr(v)}", path)
    return values


def read_reconstruction(path: str | os.PathLike) -> Reconstruction:
    """Read a reconstruction (or ground-truth) file written by :func:`write_reconstruction`.

    Raises
    ------
    InputError
        Naming the file, for invalid JSON, another schema, missing keys, malformed tracks
        (non-integer frames, non-finite coordinates) or assignments, or a non-positive ``fps``.
    """
    doc = load_json(path)
    if not isinstance(doc, dict):
        raise InputError("expected a JSON object", path)
    schema = doc.get("schema")
    if schema != SCHEMA:
        raise InputError(f"schema must be {SCHEMA!r}; got {schema!r}", path)
    sk_doc = _need(doc, "skeleton", dict, path)
    skeleton = named_skeleton(_need(sk_doc, "name", str, path, "skeleton."), path)
    cameras = tuple(str(c) for c in _need(doc, "cameras", list, path))
    frames = _int_list(doc, "frames", path)
    J = skeleton.num_joints
    tracks = []
    for i, t in enumerate(_need(doc, "tracks", list, path)):
        where = f"tracks[{i}]."
        if not isinstance(t, dict):
            raise InputError(f"tracks[{i}] must be an object", path)
        tid = _need(t, "id", int, path, where)
        if isinstance(tid, bool):
            raise InputError(f"{where}'id' must be an integer; got {tid!r}", path)
        tf = np.array(_int_list(t, "frames", path, where), dtype=np.int64)
        joints = _need(t, "joints", list, path, where)
        if len(joints) != len(tf):
            raise InputError(f"{where}joints has {len(joints)} frames; frames has {len(tf)}", path)
        pts = np.full((len(tf), J, 3), np.nan)
        for k, frame in enumerate(joints):
            if not isinstance(frame, list) or len(frame) != J:
                raise InputError(f"{where}joints[{k}] must list {J} joints for {skeleton.name}", path)
            for j, p in enumerate(frame):
                if p is None:
                    continue
                if not (isinstance(p, list) and len(p) == 3 and all(_is_coordinate(v) for v in p)):
                    raise InputError(f"{where}joints[{k}][{j}] must be [x, y, z] (finite numbers) or null; "
                                     f"got {short_repr(p)}", path)
                pts[k, j] = p
        tracks.append(Track(int(tid), tf, pts))
    cam_index = {c: i for i, c in enumerate(cameras)}
    rows, swapped = [], []
    for i, a in enumerate(_need(doc, "assignments", list, path)):
        if not isinstance(a, dict):
            raise InputError(f"assignments[{i}] must be an object", path)
        cam = a.get("camera")
        if not isinstance(cam, str) or cam not in cam_index:
            raise InputError(f"assignments[{i}] names camera {cam!r}, which is not in 'cameras'", path)
        track = a.get("track")
        if not (_is_int(a.get("frame")) and _is_int(a.get("detection")) and (track is None or _is_int(track))):
            raise InputError(f"assignments[{i}] needs integer 'frame', 'detection' and 'track' (or null)", path)
        rows.append((a["frame"], cam_index[cam], a["detection"], -1 if track is None else track))
        sw = a.get("swapped", [])
        if not isinstance(sw, list) or any(not isinstance(g, str) or g not in SWAP_BITS for g in sw):
            raise InputError(f"assignments[{i}].swapped must list some of {sorted(SWAP_BITS)}; got {sw!r}", path)
        swapped.append(sum(SWAP_BITS[g] for g in set(sw)))
    assignments = np.array(rows, dtype=np.int64).reshape(-1, 4)
    fps = doc.get("fps")
    if fps is not None and not (_is_coordinate(fps) and fps > 0):
        raise InputError(f"'fps' must be a positive number of frames per second; got {short_repr(fps)}", path)
    offsets = doc.get("time_offsets_frames")
    if offsets is not None:
        if not isinstance(offsets, list) or len(offsets) != len(cameras) or not all(map(_is_coordinate, offsets)):
            raise InputError(f"'time_offsets_frames' must hold one number per camera ({len(cameras)}); got "
                             f"{short_repr(offsets)}", path)
        offsets = tuple(float(d) for d in offsets)
    return Reconstruction(skeleton, cameras, frames, tracks, assignments,
                          None if fps is None else float(fps),
                          swapped=np.array(swapped, dtype=np.uint8), time_offsets_frames=offsets)
