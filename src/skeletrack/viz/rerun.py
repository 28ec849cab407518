"""A Rerun recording (``.rrd``) of a reconstruction: cameras, 3D skeletons, 2D poses.

Needs ``pip install "skeletrack[rerun]"`` (rerun-sdk, imported only when a recording is made); open
the file with ``rerun out.rrd``. Entities:

- ``world``: right-handed, z up (``up`` changes that);
- ``world/cameras/<name>``: each camera's pose and pinhole (intrinsics, image size);
- ``world/skeletons``: per frame, every track's bones (``bones``), joints (``joints``) and id
  (``ids``, a labelled point above the head), in the track's colour;
- ``world/cameras/<name>/skeletons``: the skeletons reprojected into that camera (with lens
  distortion, over the original images);
- ``world/cameras/<name>/poses``: with ``detections``, the input 2D poses, coloured by the track they
  joined (grey when none).

The timeline is ``frame`` (the frame numbers), and ``time`` in seconds when the frame rate is known.
Rerun's pinhole has no distortion: with distorted cameras the 2D layers sit on the image, the 3D
frustum is the undistorted model.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..camera import Rig
from ..structures import DetectionSequence, Reconstruction
from ..io._util import atomic_path
from .render import _check_frames, track_color

__all__ = ["record_rerun"]

_UNASSIGNED = (150, 150, 150)
_UP_COORDINATES = {"z": "RIGHT_HAND_Z_UP", "y": "RIGHT_HAND_Y_UP", "-y": "RIGHT_HAND_Y_DOWN",
                   "-z": "RIGHT_HAND_Z_DOWN", "x": "RIGHT_HAND_X_UP", "-x": "RIGHT_HAND_X_DOWN"}


def _import_rerun():
    try:
        import rerun as rr
    except ImportError as exc:
        raise ImportError('Rerun recordings need rerun-sdk: pip install "skeletrack[rerun]"') from exc
    return rr


def _bone_strips(skeleton, ids: np.ndarray, points: np.ndarray):
    """Bones of (K, J, D) skeletons as two-point strips with their colours (both ends finite)."""
    b = skeleton.bone_array
    strips, colors = [], []
    for tid, X in zip(ids.tolist(), points):
        ok = np.all(np.isfinite(X[b[:, 0]]), axis=1) & np.all(np.isfinite(X[b[:, 1]]), axis=1)
        for a, c in b[ok].tolist():
            strips.append(np.stack([X[a], X[c]]))
            colors.append(track_color(tid) if tid >= 0 else _UNASSIGNED)
    return strips, colors


def record_rerun(rec: Reconstruction, rig: Rig, path: str | os.PathLike, *,
                 detections: DetectionSequence | None = None, frames=None, up: str = "z",
                 application_id: str = "skeletrack") -> Path:
    """Write a Rerun recording of the cameras, the tracked 3D skeletons and the 2D poses.

    Parameters
    ----------
    rec : Reconstruction
    rig : Rig
        The calibration (cameras matched to ``rec.cameras`` by name).
    path : path
        The ``.rrd`` file to write (atomically).
    detections : DetectionSequence, optional
        The input 2D poses, logged per camera and coloured by the track each joined
        (``rec.assignments``).
    frames : iterable of int, optional
        Frames of ``rec.frames`` to record; default all.
    up : str
        World axis pointing up: ``"z"``, ``"-y"`` (CMU Panoptic), ``"y"``, ``"-z"``, ``"x"``, ``"-x"``.
    application_id : str
        Rerun's application id (the viewer groups recordings by it).

    Returns
    -------
    Path, the file written.

    Raises
    ------
    ImportError
        Without rerun-sdk.
    InputError
        For frames not in the reconstruction.
    """
    rr = _import_rerun()
    if up not in _UP_COORDINATES:
        raise ValueError(f"up must be one of {', '.join(_UP_COORDINATES)}; got {up!r}")
    path = Path(path)
    if path.suffix.lower() != ".rrd":
        raise ValueError(f"path must end in .rrd; got {str(path)!r}")
    frames = _check_frames(rec, frames)
    with atomic_path(path, suffix=".rrd") as tmp:
        stream = rr.RecordingStream(application_id)
        stream.save(tmp)
        _log(rr, stream, rec, rig, detections, frames, up)
        stream.flush()
        stream.disconnect()
    return path


def _log(rr, stream, rec: Reconstruction, rig: Rig, detections, frames, up: str) -> None:
    stream.log("world", getattr(rr.ViewCoordinates, _UP_COORDINATES[up]), static=True)
    for cam in rig:
        base = f"world/cameras/{cam.name}"
        stream.log(base, rr.Transform3D(translation=cam.center, mat3x3=cam.R.T), static=True)
        w, h = cam.size
        if w <= 0 or h <= 0:
            w, h = 2 * cam.K[0, 2], 2 * cam.K[1, 2]
        stream.log(base, rr.Pinhole(image_from_camera=cam.K, resolution=[w, h],
                                    camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.5), static=True)
    by_frame = rec.by_frame()
    labels: dict[tuple[int, int, int], int] = {}
    if detections is not None:
        cam_of = {name: i for i, name in enumerate(rec.cameras)}
        remap = {c: cam_of.get(name, -1) for c, name in enumerate(detections.rig.names)}
        for f, c, d, t in np.asarray(rec.assignments, dtype=np.int64).reshape(-1, 4).tolist():
            labels[(f, c, d)] = t
    sk = rec.skeleton
    detection_frames = set(detections.frames) if detections is not None else set()
    for f in frames:
        stream.set_time("frame", sequence=int(f))
        if rec.fps:
            stream.set_time("time", duration=float(f) / float(rec.fps))
        ids, points = by_frame.get(f, (np.zeros(0, np.int64), np.zeros((0, sk.num_joints, 3))))
        if len(ids):
            strips, colors = _bone_strips(sk, ids, points)
            stream.log("world/skeletons/bones", rr.LineStrips3D(strips, colors=colors, radii=0.012))
            ok = np.all(np.isfinite(points), axis=-1)
            joint_colors = np.repeat(np.array([track_color(t) for t in ids.tolist()]), ok.sum(axis=1), axis=0)
            stream.log("world/skeletons/joints", rr.Points3D(points[ok], colors=joint_colors, radii=0.02))
            heads, head_ids = [], []
            for tid, X in zip(ids.tolist(), points):
                good = np.all(np.isfinite(X), axis=1)
                if good.any():
                    heads.append(X[good][np.argmax(X[good] @ _up_vector(up))] + 0.15 * _up_vector(up))
                    head_ids.append(tid)
            stream.log("world/skeletons/ids", rr.Points3D(np.array(heads).reshape(-1, 3),
                                                         colors=[track_color(t) for t in head_ids],
                                                         labels=[str(t) for t in head_ids], radii=0.01,
                                                         show_labels=True))
        else:
            stream.log("world/skeletons", rr.Clear(recursive=True))
        for cam in rig:
            base = f"world/cameras/{cam.name}"
            if len(ids):
                uv = cam.project(points)
                strips, colors = _bone_strips(sk, ids, uv)
                stream.log(f"{base}/skeletons", rr.LineStrips2D(strips, colors=colors, radii=1.5))
            else:
                stream.log(f"{base}/skeletons", rr.Clear(recursive=True))
        if detections is not None and f in detection_frames:
            fd = detections[f]
            for c, (cam_name, poses) in enumerate(zip(detections.rig.names, fd.poses)):
                if cam_name not in rig.names:
                    continue
                base = f"world/cameras/{cam_name}/poses"
                if not len(poses):
                    stream.log(base, rr.Clear(recursive=True))
                    continue
                tids = np.array([labels.get((f, remap[c], d), -1) for d in range(len(poses))])
                xy = poses[:, :sk.num_joints, :2]
                strips, colors = _bone_strips(sk, tids, xy)
                stream.log(f"{base}/bones", rr.LineStrips2D(strips, colors=colors, radii=0.8))
                ok = np.all(np.isfinite(xy), axis=-1)
                pcol = np.repeat(np.array([track_color(t) if t >= 0 else _UNASSIGNED for t in tids.tolist()]),
                                 ok.sum(axis=1), axis=0)
                stream.log(f"{base}/joints", rr.Points2D(xy[ok], colors=pcol, radii=2.5))


def _up_vector(up: str) -> np.ndarray:
    axis = {"x": 0, "y": 1, "z": 2}[up[-1]]
    v = np.zeros(3)
    v[axis] = -1.0 if up.startswith("-") else 1.0
    return v
