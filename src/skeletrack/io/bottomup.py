"""Bottom-up OpenPose detections as 4D Association publishes them (joint candidates + PAF scores).

One text file per camera, ``<c>.txt``, of whitespace-separated numbers:

- header ``<skeleton type> <frame count>``; skeleton type 4 is BODY_25, the only one read here;
- per frame, for each of the 25 joints j: a count ``n_j``, then a 3 x n_j block, row-major (an x
  row, a y row and a score row). x and y are normalised: pixels are ``x * (width - 1)`` and
  ``y * (height - 1)``;
- then, per frame, 26 affinity blocks, each an n_A x n_B row-major matrix of raw PAF scores
  between the candidates of joint A and joint B, limbs in the order of
  :data:`~skeletrack.grouping.BODY25_PAF_LIMBS` (no size header: the sizes are the counts).

The files are small (about 1 MB each): :func:`read_bottomup` parses every file fully when called,
so that a malformed file fails at once, and keeps the candidates (in pixels) and the raw scores of
every frame. The grouping into people (:func:`~skeletrack.grouping.group_candidates`) runs when a
frame is loaded from the sequence, every time it is loaded (about 0.2 ms per camera and frame),
so different :class:`~skeletrack.grouping.GroupingParams` never share a cache.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..camera import Rig
from ..errors import InputError
from ..grouping import (
    BODY25_ASSEMBLY_ORDER,
    BODY25_PAF_LIMBS,
    GroupingParams,
    group_candidates,
)
from ..skeleton import get_skeleton
from ..structures import DetectionSequence, FrameDetections

__all__ = ["BottomUpFrame", "is_bottomup", "read_bottomup", "read_bottomup_file", "SKELETON_TYPES"]

logger = logging.getLogger(__name__)

#: 4D Association's skeleton-type codes; only BODY_25 (4) is read.
SKELETON_TYPES = {0: "SKEL19", 1: "SKEL17", 2: "SKEL15", 3: "COCO18", 4: "BODY25"}
_BODY25_CODE = 4
_NUM_JOINTS = 25
_MAX_SCORE = 1.5  # check_keypoints' bound on confidences
_NAME = re.compile(r"^(\d+)\.txt$")


@dataclass(frozen=True)
class BottomUpFrame:
    """One camera's bottom-up detections at one frame.

    Attributes
    ----------
    candidates : tuple of 25 arrays (n_j, 3) float64
        Per BODY_25 joint: candidates' x px, y px, detection score.
    affinities : tuple of 26 arrays (n_A, n_B) float64
        Raw PAF scores per limb of :data:`~skeletrack.grouping.BODY25_PAF_LIMBS`.
    """

    candidates: tuple[np.ndarray, ...]
    affinities: tuple[np.ndarray, ...]

    def group(self, params: GroupingParams = GroupingParams()) -> np.ndarray:
        """(D, 25, 3) float64 poses, x px, y px, confidence, by OpenPose's parse."""
        return group_candidates(self.candidates, self.affinities, BODY25_PAF_LIMBS, _NUM_JOINTS, params,
                                order=BODY25_ASSEMBLY_ORDER)


def _first_line(path: Path) -> str:
    with open(path, "rb") as fh:
        return fh.readline(256).decode("ascii", errors="replace")


def _has_header(path: Path) -> bool:
    try:
        parts = _first_line(path).split()
    except OSError:
        return False
    return len(parts) == 2 and all(p.isdigit() for p in parts)


def _numbered_files(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.is_file() and _NAME.match(p.name)),
                  key=lambda p: int(p.stem))


def is_bottomup(path: str | os.PathLike) -> bool:
    """Whether ``path`` looks like 4D Association detections.

    That is a file named ``<n>.txt`` whose first line is two integers (``<skeleton type> <frame
    count>``), or a folder holding at least one such file and no ``<n>.txt`` file without that
    header. Only first lines are read.
    """
    path = Path(path)
    if path.is_file():
        return bool(_NAME.match(path.name)) and _has_header(path)
    if path.is_dir():
        files = _numbered_files(path)
        return bool(files) and all(_has_header(p) for p in files)
    return False


def _tokens(path: Path) -> np.ndarray:
    """All numbers of a file as float64; InputError naming the frame of a bad token."""
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path) from None
    words = text.split()
    try:
        values = np.array(words, dtype=float)
        bad = None if np.all(np.isfinite(values)) else int(np.flatnonzero(~np.isfinite(values))[0])
    except ValueError:
        bad = len(words) - 1
        for i, w in enumerate(words):
            try:
                np.array(w, dtype=float)
            except ValueError:
                bad = i
                break
        values = np.array(words[:bad], dtype=float)
        nonfinite = np.flatnonzero(~np.isfinite(values))
        if nonfinite.size:
            bad = int(nonfinite[0])
    if bad is None:
        return values
    where = "in the header" if bad < 2 else f"in frame {_frame_at(values, bad)}"
    raise InputError(f"number {bad + 1} is {words[bad]!r}, not a finite number ({where})", path)


def _frame_at(values: np.ndarray, pos: int) -> int:
    """The frame whose numbers include position ``pos`` (``values`` holds at least those before)."""
    i, k = 2, 0
    while True:
        counts = []
        for _ in range(_NUM_JOINTS):
            if i >= pos:
                return k
            n = values[i]
            if not (n >= 0 and n == int(n)):
                return k
            counts.append(int(n))
            i += 1 + 3 * int(n)
        i += sum(counts[a] * counts[b] for a, b in BODY25_PAF_LIMBS)
        if i > pos:
            return k
        k += 1


def _walk(path: Path, values: np.ndarray, check_end: bool = True) -> list[tuple[list, list]]:
    """Split a file's numbers into frames of (25 candidate blocks, 26 affinity blocks)."""
    if values.size < 2:
        raise InputError("missing header '<skeleton type> <frame count>'", path)
    skel_type, num_frames = values[0], values[1]
    if skel_type != int(skel_type) or num_frames != int(num_frames) or num_frames < 0:
        raise InputError(f"header must be two integers '<skeleton type> <frame count>'; got "
                         f"{values[0]:g} {values[1]:g}", path)
    if int(skel_type) != _BODY25_CODE:
        name = SKELETON_TYPES.get(int(skel_type), "unknown")
        raise InputError(f"unsupported skeleton type {int(skel_type)} ({name}); only 4 (BODY_25) is read", path)
    num_frames = int(num_frames)
    total = values.size
    i = 2
    frames = []
    for k in range(num_frames):
        if i == total:
            raise InputError(f"the header says {num_frames} frames but the file ends after {k} "
                             f"(in frame {k})", path)
        counts = []
        blocks = []
        for j in range(_NUM_JOINTS):
            if i >= total:
                raise InputError(f"truncated: ran out of numbers in frame {k} (count of joint {j})", path)
            n = values[i]
            if n < 0 or n != int(n):
                raise InputError(f"candidate count of joint {j} in frame {k} is {n:g}, not a "
                                 "non-negative integer", path)
            n = int(n)
            i += 1
            if i + 3 * n > total:
                raise InputError(f"truncated: ran out of numbers in frame {k} (candidates of joint {j})", path)
            blocks.append(values[i:i + 3 * n].reshape(3, n).T)
            counts.append(n)
            i += 3 * n
        mats = []
        for a, b in BODY25_PAF_LIMBS:
            size = counts[a] * counts[b]
            if i + size > total:
                raise InputError(f"truncated: ran out of numbers in frame {k} (affinities of limb "
                                 f"({a}, {b}))", path)
            mats.append(values[i:i + size].reshape(counts[a], counts[b]))
            i += size
        frames.append((blocks, mats))
    if check_end and i != total:
        raise InputError(f"the header says {num_frames} frames but {total - i} more numbers follow "
                         f"frame {num_frames - 1}", path)
    return frames


def read_bottomup_file(path: str | os.PathLike, image_size: tuple[int, int]) -> list[BottomUpFrame]:
    """Parse one camera's file of candidates and affinities.

    Parameters
    ----------
    path : str or PathLike
        A ``<c>.txt`` file.
    image_size : (int, int)
        Width and height of the camera's images, px (coordinates scale by ``size - 1``).

    Returns
    -------
    list of BottomUpFrame, one per frame, frame k at index k.

    Raises
    ------
    InputError
        Naming the file (and the frame): a non-numeric token, a bad or unsupported header, a
        negative or fractional count, a truncated file, a frame count that disagrees with the
        header, or a candidate score outside [0, 1.5].
    """
    path = Path(path)
    w, h = (int(v) for v in image_size)
    if w < 2 or h < 2:
        raise InputError(f"image size must be known to scale normalised coordinates; got {image_size}", path)
    scale = np.array([w - 1.0, h - 1.0, 1.0])
    out = []
    for k, (blocks, mats) in enumerate(_walk(path, _tokens(path))):
        cands = []
        for j, block in enumerate(blocks):
            s = block[:, 2]
            if s.size and (s.min() < 0 or s.max() > _MAX_SCORE):
                raise InputError(f"frame {k}, joint {j}: candidate scores must lie in [0, {_MAX_SCORE}]; "
                                 f"got {s.min():.3g}..{s.max():.3g}", path)
            cands.append(block * scale)
        out.append(BottomUpFrame(tuple(cands), tuple(mats)))
    return out


def _match_cameras(files: list[Path], rig: Rig) -> dict[int, Path]:
    """Map rig index -> file: by exact name, else by the number in the camera's name."""
    digits = {}
    for c, name in enumerate(rig.names):
        found = re.findall(r"\d+", name)
        if len(found) == 1:
            digits.setdefault(int(found[0]), []).append(c)
    matched: dict[int, Path] = {}
    for path in files:
        if path.stem in rig.names:
            c = rig.index(path.stem)
        else:
            hits = digits.get(int(path.stem), [])
            if len(hits) != 1:
                why = "no camera" if not hits else f"several cameras ({[rig.names[c] for c in hits]})"
                raise InputError(f"{why} of the rig {list(rig.names)} matches camera number {int(path.stem)}",
                                 path)
            c = hits[0]
        if c in matched:
            raise InputError(f"camera {rig.names[c]!r} matches both {matched[c].name} and {path.name}", path)
        matched[c] = path
    return matched


def read_bottomup(path: str | os.PathLike, rig: Rig, params: GroupingParams = GroupingParams()) -> DetectionSequence:
    """Read 4D Association bottom-up detections and group them into people per frame.

    Parameters
    ----------
    path : str or PathLike
        The ``detection/`` folder of ``<c>.txt`` files (or one such file). File ``<c>.txt`` is the
        camera named ``<c>`` in ``rig``, or else the one whose name holds the number c
        (``"cam_03"`` for ``3.txt``).
    rig : Rig
        The cameras; each must know its image size. Cameras without a file are left out (logged).
    params : GroupingParams
        The grouping of candidates into people (OpenPose's parse).

    Returns
    -------
    DetectionSequence
        Skeleton ``body25``; frames 0..F-1 as in the files; the rig is the cameras that have a file,
        in ``rig`` order. A frame's poses for camera c are ``(D_c, 25, 3)``, x px, y px,
        confidence; detection index d is the person's index in the grouping's output for that
        frame (:func:`~skeletrack.grouping.group_candidate_indices`: the order the assembly started
        the people in), so it is not an identity across frames.

    Raises
    ------
    InputError
        If the folder holds no ``<c>.txt`` file, a file matches no camera (or several), a matched
        camera has no image size, files disagree on their frame count, or a file is malformed
        (:func:`read_bottomup_file`).

    Example
    -------
    >>> seq = read_bottomup("shelf/4da/detection", rig)  # doctest: +SKIP
    >>> seq[0].poses[0].shape  # doctest: +SKIP
    (3, 25, 3)
    """
    path = Path(path)
    if path.is_dir():
        files = _numbered_files(path)
        if not files:
            raise InputError("no <camera>.txt detection files in this folder", path)
    elif path.is_file():
        if not _NAME.match(path.name):
            raise InputError("a detection file must be named <camera number>.txt", path)
        files = [path]
    else:
        raise InputError("no such file or folder", path)
    matched = _match_cameras(files, rig)
    order = sorted(matched)
    dropped = [rig.names[c] for c in range(len(rig)) if c not in matched]
    if dropped:
        logger.warning("%s: no detection file for cameras %s; leaving them out", path, dropped)
    per_camera = []
    for c in order:
        cam = rig[c]
        if min(cam.size) < 2:
            raise InputError(f"camera {cam.name!r} has no image size; it is needed to scale the "
                             "normalised coordinates", matched[c])
        per_camera.append(read_bottomup_file(matched[c], cam.size))
    lengths = {len(frames) for frames in per_camera}
    if len(lengths) > 1:
        desc = ", ".join(f"{matched[c].name}: {len(f)}" for c, f in zip(order, per_camera))
        raise InputError(f"the files disagree on the number of frames ({desc})", path)
    num_frames = lengths.pop()

    def load(frame: int) -> FrameDetections:
        if not 0 <= frame < num_frames:
            raise KeyError(f"frame {frame} is not in {path} (frames 0..{num_frames - 1})")
        return FrameDetections(frame, tuple(frames[frame].group(params) for frames in per_camera))

    sub = rig.subset(rig.names[c] for c in order)
    return DetectionSequence(sub, get_skeleton("body25"), range(num_frames), load, source=str(path))
