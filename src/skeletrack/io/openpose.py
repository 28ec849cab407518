"""OpenPose JSON detections: one folder per camera, one file per frame.

Layout read and written::

    <folder>/
        cam01_json/                      # any name matching a camera (see io.matching)
            cam01.000000.json            # Pose2Sim style, or
            video_000000000000_keypoints.json   # as OpenPose --write_json names them
        cam02_json/...

The frame number is the last group of digits in a file's stem. Each file is
``{"version": ..., "people": [{"person_id": [-1], "pose_keypoints_2d": [x0, y0, c0, ...]}, ...]}``
with ``(0, 0, 0)`` for an undetected joint.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..camera import Rig
from ..errors import InputError
from ..skeleton import Skeleton, get_skeleton, guess_skeleton
from ..structures import DetectionSequence, FrameDetections, check_keypoints
from ._util import atomic_write_text, frame_number, load_json, resolve_skeleton, short_repr
from .layout import layout_candidates, settle_layout
from .matching import match_rig

__all__ = ["read_openpose", "write_openpose", "camera_folders"]

logger = logging.getLogger(__name__)

# Files scanned for a first non-empty pose when the skeleton is guessed.
_GUESS_SCAN_FILES = 500
_EMPTY_KEYS = (
    "face_keypoints_2d", "hand_left_keypoints_2d", "hand_right_keypoints_2d",
    "pose_keypoints_3d", "face_keypoints_3d", "hand_left_keypoints_3d", "hand_right_keypoints_3d",
)


def camera_folders(root: str | os.PathLike, rig: Rig) -> tuple[Rig, list[Path]]:
    """The per-camera subfolders of a detection folder, matched to the rig's cameras.

    Returns
    -------
    (Rig, list of Path)
        The cameras that have a folder, in calibration order, and their folders. Cameras without
        one are logged (one line) and left out.

    Raises
    ------
    InputError
        ``root`` is not a folder or has no subfolder; a subfolder matches no camera or is ambiguous
        (see :func:`~skeletrack.io.matching.match_folders`).
    """
    root = Path(root)
    if not root.exists():
        raise InputError("detection folder not found", root)
    if not root.is_dir():
        raise InputError("expected a folder with one subfolder of JSON files per camera; got a file", root)
    subdirs = sorted(d for d in root.iterdir() if d.is_dir() and not d.name.startswith("."))
    if not subdirs:
        raise InputError("no camera subfolders: expected one subfolder of JSON files per camera", root)
    return match_rig(rig, {d.name: d for d in subdirs}, root, missing="detection folder")


def _list_frames(folder: Path) -> dict[int, Path]:
    """``{frame: file}`` of the JSON files of one camera folder."""
    files: dict[int, Path] = {}
    # scandir: the file type comes with the listing (no stat per file); sorted by name, as Paths in
    # one folder sort, without comparing Path objects (a tenth of a second on 600 frames x 4 cameras).
    with os.scandir(folder) as listing:
        entries = sorted(((e.name, e.is_file()) for e in listing), key=lambda e: e[0])
    for name, is_file in entries:
        f = folder / name
        if not (f.suffix.lower() == ".json" and is_file):
            continue
        n = frame_number(f.stem)
        if n is None:
            raise InputError("no frame number in the file name (expected digits, e.g. cam01.000012.json)", f)
        if n in files:
            raise InputError(f"files {files[n].name!r} and {f.name!r} both hold frame {n}", folder)
        files[n] = f
    if not files:
        raise InputError("no OpenPose JSON files in the camera folder", folder)
    return files


def _people(path: Path) -> list:
    data = load_json(path)
    if not isinstance(data, dict) or "people" not in data:
        got = f"keys {sorted(data)}" if isinstance(data, dict) else type(data).__name__
        raise InputError(f"missing key 'people' (not an OpenPose JSON file?); got {got}", path)
    people = data["people"]
    if not isinstance(people, list):
        raise InputError(f"'people' must be a list; got {short_repr(people)}", path)
    return people


def _keypoints(person: Any, d: int, path: Path) -> list:
    if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
        raise InputError(f"person {d} has no 'pose_keypoints_2d'", path)
    kp = person["pose_keypoints_2d"]
    if not isinstance(kp, list):
        raise InputError(f"person {d}: 'pose_keypoints_2d' must be a list; got {short_repr(kp)}", path)
    if len(kp) % 3:
        raise InputError(f"person {d}: 'pose_keypoints_2d' has {len(kp)} values, not a multiple of 3", path)
    return kp


_NUMBERS = frozenset((float, int))  # JSON numbers; bool (a subclass of int) is not one


def _parse_file(path: Path, skeleton: Skeleton) -> np.ndarray:
    """(D, J, 3) float64 poses of one OpenPose file (see ``check_keypoints``).

    The file's poses are converted and checked together; only a file that fails a check is read
    again pose by pose (:func:`_parse_people`), for the error naming the pose and the problem.
    """
    people = _people(path)
    J, K = skeleton.num_joints, skeleton.num_keypoints
    kps = [person.get("pose_keypoints_2d") if isinstance(person, dict) else None for person in people]
    good = all(type(kp) is list and (not kp or (len(kp) == 3 * K and _NUMBERS.issuperset(map(type, kp))))
               for kp in kps)
    if good and kps:
        try:
            arr = np.array([kp or [0.0] * (3 * K) for kp in kps], dtype=float).reshape(len(kps), K, 3)
        except OverflowError:  # JSON integers are unbounded
            good = False
        else:
            conf = arr[..., 2]
            good = bool(np.isfinite(arr).all() and conf.min() >= 0 and conf.max() <= 1.5)
    out = arr[:, :J] if good and kps else _parse_people(people, path, skeleton)  # whole-body: named joints first
    try:
        return check_keypoints(out, J, what=f"poses of {path.name}")
    except ValueError as e:
        raise InputError(str(e), path) from None


def _parse_people(people: list, path: Path, skeleton: Skeleton) -> np.ndarray:
    """(D, J, 3) poses of one file, checked pose by pose: raises the InputError naming the first bad
    pose and what is wrong with it."""
    J, K = skeleton.num_joints, skeleton.num_keypoints
    out = np.zeros((len(people), J, 3))
    for d, person in enumerate(people):
        kp = _keypoints(person, d, path)
        if not kp:
            continue  # kept as an all-missing pose so that detection indices match the file
        if len(kp) != 3 * K:
            raise InputError(f"person {d} has {len(kp) // 3} keypoints; {skeleton.name} expects {K}", path)
        for v in kp:
            if type(v) is not float and type(v) is not int:
                raise InputError(f"person {d}: 'pose_keypoints_2d' holds a non-number {short_repr(v)}", path)
        try:
            arr = np.array(kp, dtype=float).reshape(K, 3)
        except OverflowError:  # JSON integers are unbounded
            raise InputError(f"person {d}: 'pose_keypoints_2d' holds a number too large for a float", path) from None
        if not np.all(np.isfinite(arr)):
            raise InputError(f"person {d}: 'pose_keypoints_2d' holds NaN or infinite values", path)
        conf = arr[:, 2]
        if conf.min() < 0 or conf.max() > 1.5:
            raise InputError(
                f"person {d}: confidences must lie in [0, 1.5]; got {conf.min():.3g} .. {conf.max():.3g}", path
            )
        # Whole-body layouts: the named joints come first; the extras are not part of the pose.
        out[d] = arr[:J]
    return out


def _guess(files: list[dict[int, Path]], frames: list[int], root: Path) -> Skeleton:
    """The skeleton of the first non-empty pose (scanning at most ``_GUESS_SCAN_FILES`` files)."""
    scanned = 0
    for frame in frames:
        for per_camera in files:
            path = per_camera.get(frame)
            if path is None:
                continue
            for d, person in enumerate(_people(path)):
                kp = _keypoints(person, d, path)
                if kp:
                    try:
                        skeleton = guess_skeleton(len(kp) // 3)
                    except ValueError as e:
                        raise InputError(f"person {d}: {e}; pass the skeleton explicitly", path) from None
                    if not layout_candidates(skeleton.num_keypoints):  # else settle_layout says which
                        logger.info("%s: %d keypoints per person, read as %s", root, len(kp) // 3, skeleton.name)
                    return skeleton
            scanned += 1
            if scanned >= _GUESS_SCAN_FILES:
                logger.warning(
                    "%s: no person in the first %d files; assuming body25 (pass skeleton= to choose)", root, scanned
                )
                return get_skeleton("body25")
    logger.warning("%s: no person in any file; assuming body25", root)
    return get_skeleton("body25")


class _Loader:
    """Reads one frame of every camera on demand."""

    def __init__(self, root: Path, files: list[dict[int, Path]], skeleton: Skeleton, frames: Sequence[int]):
        self.root, self.files, self.skeleton = root, files, skeleton
        self.frames = frozenset(frames)

    def __call__(self, frame: int) -> FrameDetections:
        if frame not in self.frames:
            raise KeyError(f"frame {frame} is not in {self.root}")
        empty = np.zeros((0, self.skeleton.num_joints, 3))
        poses = tuple(
            empty.copy() if (f := per_camera.get(frame)) is None else _parse_file(f, self.skeleton)
            for per_camera in self.files
        )
        return FrameDetections(frame, poses)


def read_openpose(path: str | os.PathLike, rig: Rig, skeleton: Skeleton | str | None = None) -> DetectionSequence:
    """Read OpenPose JSON detections, one subfolder per camera, lazily.

    Parameters
    ----------
    path : path-like
        Folder with one subfolder of per-frame JSON files per camera (module docstring).
    rig : Rig
        The calibration; subfolders are matched to its camera names
        (:func:`~skeletrack.io.matching.match_folders`).
    skeleton : Skeleton or str, optional
        Keypoint layout; read from the keypoint count of the first non-empty pose when omitted. 25
        keypoints fit BODY_25 and BODY_25B: the poses tell which
        (:func:`~skeletrack.io.layout.settle_layout`), also when ``skeleton`` names one.

    Returns
    -------
    DetectionSequence
        Over the cameras that have a folder (calibration order; the others are logged and left
        out) and the union of their frame numbers, ascending. Frame ``t`` gives per camera a
        ``(D, J, 3)`` float64 array (x px, y px, confidence; NaN and 0 for missing joints), pose
        ``d`` being person ``d`` of the file; a camera without a file for that frame gives
        ``(0, J, 3)``. Files are parsed when their frame is requested.

    Raises
    ------
    InputError
        While listing: no subfolder, a folder matching no camera or ambiguous, a folder without
        JSON files, a file name without a frame number, an unknown ``skeleton``. While reading a
        frame: truncated or invalid JSON, non-UTF-8 or empty file, no ``people`` key, a wrong
        keypoint count, non-numeric, NaN or infinite values, confidences outside [0, 1.5]. The
        message names the file. A :class:`~skeletrack.io.layout.LayoutError` when the poses show
        another 25-point layout than ``skeleton``, an InputError when they disagree among
        themselves and ``skeleton`` is omitted.

    Example
    -------
    >>> seq = read_openpose("project/pose", read_calibration("project/calibration"))  # doctest: +SKIP
    >>> first = seq[seq.frames[0]]  # doctest: +SKIP
    >>> first.poses[0].shape  # doctest: +SKIP
    (3, 25, 3)
    """
    root = Path(path)
    sub_rig, folders = camera_folders(root, rig)
    files = [_list_frames(folder) for folder in folders]
    frames = sorted(set().union(*files))
    for name, per_camera in zip(sub_rig.names, files):
        missing = len(frames) - len(per_camera)
        if missing:
            first = next(f for f in frames if f not in per_camera)
            logger.info("camera %s: no file for %d of %d frames (first: %d); read as no detection",
                        name, missing, len(frames), first)
    skel = resolve_skeleton(skeleton, root, lambda: _guess(files, frames, root))
    provisional = _Loader(root, files, skel, frames)
    skel = settle_layout(lambda f: provisional(f).poses, frames, skel, asked=skeleton is not None, where=root)
    return DetectionSequence(sub_rig, skel, frames, _Loader(root, files, skel, frames), source=str(root),
                             from_files=True)


def _flat_keypoints(pose: np.ndarray, num_keypoints: int, decimals: int | None) -> list[float]:
    """One (J, 3) pose as OpenPose's flat list; missing joints (NaN) as 0, 0, 0."""
    kp = np.array(pose, dtype=float)
    missing = ~np.all(np.isfinite(kp), axis=1)
    kp[missing] = 0.0
    if num_keypoints > len(kp):
        kp = np.vstack([kp, np.zeros((num_keypoints - len(kp), 3))])
    if decimals is not None:
        kp = np.round(kp, decimals)
    return kp.reshape(-1).tolist()


def write_openpose(
    frames: Iterable[FrameDetections],
    rig: Rig,
    folder: str | os.PathLike,
    file_pattern: str = "{camera}.{frame:06d}.json",
    dir_pattern: str = "{camera}_json",
    person_ids: Mapping[tuple[int, int], Sequence[int]] | None = None,
    *,
    skeleton: Skeleton | str | None = None,
    decimals: int | None = None,
) -> dict[str, Path]:
    """Write 2D poses as OpenPose JSON, one folder per camera and one file per frame.

    Every camera gets a file for every frame, with an empty ``people`` list when it has no pose,
    so that :func:`read_openpose` gives back the same frames and detection indices. Each file is
    written atomically.

    Parameters
    ----------
    frames : iterable of FrameDetections
        For instance a :class:`~skeletrack.structures.DetectionSequence`. ``poses[c]`` is a
        ``(D, J, 3)`` array (x px, y px, confidence) for camera ``c`` of ``rig``.
    rig : Rig
        The cameras, in the order of ``poses``; names fill the patterns.
    folder : path-like
        Output root, created if needed.
    file_pattern, dir_pattern : str
        ``str.format`` patterns with fields ``camera`` (name), ``index`` (camera index) and, for
        files, ``frame``. Keep the frame number as the last digits of the file name so that
        :func:`read_openpose` reads it back. The defaults give Pose2Sim's layout:
        ``cam01_json/cam01.000012.json``.
    person_ids : mapping, optional
        ``{(frame, camera_index): ids}`` with one integer id per pose (a track id, say), written
        as ``person_id: [id]``; poses without an entry get ``-1``, as OpenPose writes.
    skeleton : Skeleton or str, optional
        When given, poses must have its ``num_joints`` joints and are padded with undetected
        keypoints to its ``num_keypoints`` (whole-body layouts).
    decimals : int, optional
        Round values to this many decimals (smaller files); full precision by default.

    Returns
    -------
    dict of str to Path
        The folder written for each camera.

    Raises
    ------
    ValueError
        A frame with a number of pose arrays other than ``len(rig)``, a pose array not
        ``(D, J, 3)``, a ``person_ids`` entry of the wrong length, or patterns that give the same
        path to two cameras or two frames.

    Example
    -------
    >>> write_openpose(seq, seq.rig, "project/pose")  # doctest: +SKIP
    {'cam01': PosixPath('project/pose/cam01_json'), ...}
    """
    root = Path(folder)
    skel = get_skeleton(skeleton) if skeleton is not None else None
    dirs = [root / dir_pattern.format(camera=cam.name, index=c) for c, cam in enumerate(rig)]
    if len(set(dirs)) != len(dirs):
        raise ValueError(f"dir_pattern {dir_pattern!r} gives the same folder to several cameras")
    probe = [file_pattern.format(camera=rig[0].name, index=0, frame=f) for f in (0, 1)]
    if probe[0] == probe[1]:
        raise ValueError(f"file_pattern {file_pattern!r} must contain the frame number ({{frame}})")
    if frame_number(Path(file_pattern.format(camera=rig[0].name, index=0, frame=7)).stem) != 7:
        logger.warning("file_pattern %r does not end with the frame number; read_openpose cannot read it back",
                       file_pattern)
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
    written = 0
    for fd in frames:
        if len(fd.poses) != len(rig):
            raise ValueError(f"frame {fd.frame} has poses for {len(fd.poses)} cameras; the rig has {len(rig)}")
        for c, cam in enumerate(rig):
            poses = np.asarray(fd.poses[c], dtype=float)
            if poses.size == 0:
                poses = poses.reshape(0, 0, 3)
            if poses.ndim != 3 or poses.shape[2] != 3:
                raise ValueError(f"poses[{c}] of frame {fd.frame} must be (D, J, 3); got {poses.shape}")
            if skel is not None and len(poses) and poses.shape[1] != skel.num_joints:
                raise ValueError(
                    f"poses[{c}] of frame {fd.frame} must have {skel.num_joints} joints for {skel.name}; "
                    f"got {poses.shape}"
                )
            ids = None if person_ids is None else person_ids.get((fd.frame, c))
            ids = [-1] * len(poses) if ids is None else [int(i) for i in ids]
            if len(ids) != len(poses):
                raise ValueError(
                    f"person_ids[({fd.frame}, {c})] has {len(ids)} ids for {len(poses)} poses"
                )
            K = skel.num_keypoints if skel is not None else poses.shape[1]
            people = []
            for pid, pose in zip(ids, poses):
                person = {"person_id": [pid], "pose_keypoints_2d": _flat_keypoints(pose, K, decimals)}
                person.update({key: [] for key in _EMPTY_KEYS})
                people.append(person)
            name = file_pattern.format(camera=cam.name, index=c, frame=fd.frame)
            atomic_write_text(dirs[c] / name, json.dumps({"version": 1.3, "people": people}))
            written += 1
    logger.debug("wrote %d OpenPose files under %s", written, root)
    return {cam.name: d for cam, d in zip(rig, dirs)}
