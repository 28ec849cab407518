"""Ground truth of the TUM Shelf benchmark: 4D Association's ``gt.txt`` and TUM's ``actorsGT.mat``.

Both give, per frame, the annotated people (TUM actor index 0..3) with the 14 Shelf joints in
metres (layout ``shelf14`` of :mod:`skeletrack.skeleton`), plus the mid-hip used by the torso part
of the PCP protocol. Frame numbers are those of each source: ``gt.txt`` counts from 0 (its frame k
is detection frame k of the 4D Association files), ``actorsGT.mat`` uses the sequence's python
index (300..600 for the standard test range), so ``gt.txt`` frame k is ``actorsGT.mat`` frame
300 + k; :meth:`ShelfTruth.shifted` renumbers either.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from ..errors import InputError
from ..skeleton import Skeleton, get_skeleton

__all__ = ["ShelfTruth", "read_shelf_gt", "read_actors_gt_mat"]

_NUM_SHELF = 14
_HIPS = (2, 3)  # RHip, LHip in shelf14: the mid-hip is their mean


@dataclass(frozen=True, eq=False)
class ShelfTruth:
    """Annotated 3D people per frame.

    Attributes
    ----------
    frames : (F,) int64
        Frame numbers, ascending.
    person_ids : tuple of F arrays (P_f,) int64
        TUM actor index of each annotated person.
    joints : tuple of F arrays (P_f, 14, 3) float64, metres
        The ``shelf14`` joints; NaN where not annotated.
    mid_hip : tuple of F arrays (P_f, 3) float64, metres
    source : str
        The file read.
    """

    frames: np.ndarray
    person_ids: tuple[np.ndarray, ...]
    joints: tuple[np.ndarray, ...]
    mid_hip: tuple[np.ndarray, ...]
    source: str = ""

    def __len__(self) -> int:
        return int(len(self.frames))

    @property
    def skeleton(self) -> Skeleton:
        return get_skeleton("shelf14")

    def index(self, frame: int) -> int:
        """Position of a frame number in :attr:`frames`; ``KeyError`` if absent."""
        i = int(np.searchsorted(self.frames, frame))
        if i == len(self.frames) or self.frames[i] != frame:
            raise KeyError(f"frame {frame} is not in the ground truth ({self.source})")
        return i

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(person_ids (P,), joints (P, 14, 3) m, mid_hip (P, 3) m)`` of one frame number."""
        i = self.index(frame)
        return self.person_ids[i], self.joints[i], self.mid_hip[i]

    def shifted(self, offset: int) -> "ShelfTruth":
        """The same truth with every frame number plus ``offset``."""
        return ShelfTruth(self.frames + int(offset), self.person_ids, self.joints, self.mid_hip, self.source)

    def person_frames(self) -> int:
        """Number of (person, frame) annotations."""
        return int(sum(len(p) for p in self.person_ids))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def read_shelf_gt(path: str | os.PathLike) -> ShelfTruth:
    """Read 4D Association's Shelf ground truth ``gt.txt``.

    Layout: whitespace-separated numbers; header ``15 <frame count>``; per frame the number of
    people, then per person its id and a 4 x 15 row-major block (x, y, z, valid), metres. Joints
    0..13 are the Shelf joints, 14 the mid-hip; a joint with valid 0 is NaN.

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    ShelfTruth
        Frames 0..F-1 as in the file.

    Raises
    ------
    InputError
        Naming the file (and the frame) for a non-numeric or non-finite token, a bad header, a
        negative or fractional count or id, a repeated id in a frame, a truncated file or extra
        numbers.
    """
    path = Path(path)
    try:
        words = path.read_text(encoding="ascii", errors="replace").split()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path) from None
    try:
        v = np.array(words, dtype=float)
    except ValueError:
        bad = next(w for w in words if not _is_number(w))
        raise InputError(f"non-numeric token {bad!r}", path) from None
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.isfinite(v))[0])
        raise InputError(f"number {bad + 1} is {words[bad]!r}, not a finite number", path)
    if v.size < 2 or v[0] != 15 or v[1] < 0 or v[1] != int(v[1]):
        head = " ".join(words[:2])
        raise InputError(f"header must be '15 <frame count>' (14 Shelf joints + mid-hip); got {head!r}", path)
    num_joints, num_frames = 15, int(v[1])
    block = 4 * num_joints
    i = 2
    ids_all, joints_all, hips_all = [], [], []
    for k in range(num_frames):
        if i >= v.size:
            raise InputError(f"truncated: the header says {num_frames} frames, the file ends in frame {k}", path)
        n = v[i]
        if n < 0 or n != int(n):
            raise InputError(f"frame {k}: person count {n:g} is not a non-negative integer", path)
        n = int(n)
        i += 1
        if i + n * (1 + block) > v.size:
            raise InputError(f"truncated: ran out of numbers in frame {k}", path)
        rows = v[i:i + n * (1 + block)].reshape(n, 1 + block)
        i += n * (1 + block)
        ids = rows[:, 0]
        if np.any(ids < 0) or np.any(ids != np.round(ids)):
            raise InputError(f"frame {k}: person ids must be non-negative integers; got {ids.tolist()}", path)
        ids = ids.astype(np.int64)
        if len(set(ids.tolist())) != len(ids):
            raise InputError(f"frame {k}: repeated person id in {ids.tolist()}", path)
        xyzv = rows[:, 1:].reshape(n, 4, num_joints)
        pts = np.transpose(xyzv[:, :3], (0, 2, 1)).copy()  # (n, 15, 3)
        pts[xyzv[:, 3] == 0] = np.nan
        ids_all.append(_frozen(ids))
        joints_all.append(_frozen(pts[:, :_NUM_SHELF].copy()))
        hips_all.append(_frozen(pts[:, _NUM_SHELF].copy()))
    if i != v.size:
        raise InputError(f"the header says {num_frames} frames but {v.size - i} more numbers follow", path)
    return ShelfTruth(_frozen(np.arange(num_frames, dtype=np.int64)), tuple(ids_all), tuple(joints_all),
                      tuple(hips_all), str(path))


def _is_number(word: str) -> bool:
    try:
        np.array(word, dtype=float)
    except ValueError:
        return False
    return True


def read_actors_gt_mat(path: str | os.PathLike, frames: Iterable[int] = range(300, 601)) -> ShelfTruth:
    """Read TUM's original Shelf (or Campus) ground truth ``actorsGT.mat``.

    ``actor3D[0][p][f, 0]`` is actor p's (14, 3) joints in metres at frame f, or an empty array
    when the actor is not annotated then.

    Parameters
    ----------
    path : str or PathLike
    frames : iterable of int
        Python frame indices to read (default: the standard Shelf test range 300..600).

    Returns
    -------
    ShelfTruth
        Frames numbered as asked; per frame the annotated actors in ascending index; mid-hip is
        the mean of the two hips.

    Raises
    ------
    InputError
        If the file is not a MATLAB file, has no ``actor3D``, holds entries that are neither
        (14, 3) nor empty, or is shorter than a requested frame.
    """
    from scipy.io import loadmat  # scipy.io is slow to import; only this reader needs it
    from scipy.io.matlab import MatReadError

    path = Path(path)
    if not path.is_file():
        raise InputError("no such file" if not path.exists() else "expected a file; got a folder", path)
    try:
        mat = loadmat(path)
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except (MatReadError, ValueError, TypeError, OSError) as exc:
        raise InputError(f"not a readable MATLAB file ({exc})", path) from None
    if "actor3D" not in mat:
        raise InputError(f"no 'actor3D' variable (found {sorted(k for k in mat if not k.startswith('__'))})", path)
    actors = np.asarray(mat["actor3D"])
    if actors.dtype != object or actors.ndim != 2 or actors.shape[0] != 1:
        raise InputError(f"'actor3D' must be a 1 x P cell array; got {actors.dtype} {actors.shape}", path)
    actors = [np.asarray(a) for a in actors[0]]
    wanted = np.array(sorted({int(f) for f in frames}), dtype=np.int64)
    for p, a in enumerate(actors):
        if a.dtype != object or a.ndim != 2 or a.shape[1] != 1:
            raise InputError(f"actor3D{{{p + 1}}} must be an F x 1 cell array; got {a.dtype} {a.shape}", path)
        if wanted.size and (wanted[0] < 0 or wanted[-1] >= a.shape[0]):
            raise InputError(f"actor3D{{{p + 1}}} has frames 0..{a.shape[0] - 1}; asked for "
                             f"{wanted[0]}..{wanted[-1]}", path)
    ids_all, joints_all, hips_all = [], [], []
    for f in wanted.tolist():
        ids, pts = [], []
        for p, a in enumerate(actors):
            x = np.asarray(a[f, 0], dtype=float)
            if x.size == 0:
                continue
            if x.shape != (_NUM_SHELF, 3):
                raise InputError(f"actor3D{{{p + 1}}} frame {f} is {x.shape}, not (14, 3) or empty", path)
            ids.append(p)
            pts.append(x)
        joints = np.array(pts, dtype=float).reshape(len(pts), _NUM_SHELF, 3)
        ids_all.append(_frozen(np.array(ids, dtype=np.int64)))
        joints_all.append(_frozen(joints))
        hips_all.append(_frozen(joints[:, list(_HIPS)].mean(axis=1)))
    return ShelfTruth(_frozen(wanted), tuple(ids_all), tuple(joints_all), tuple(hips_all), str(path))
