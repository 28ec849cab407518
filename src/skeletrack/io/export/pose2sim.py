"""A Pose2Sim project's ``pose-3d/`` files.

Pose2Sim projects (:func:`write_pose2sim_outputs`): the ``.trc`` files go to
``PROJECT_DIR/pose-3d/<trial>_P<n>_<first>-<end>.trc``, Pose2Sim's multi-person naming as its demo
session has it (``<trial>`` the folder's name; ``<first>-<end>`` the track's first input frame and
one past its last, so 100 frames from 0 are ``_0-100``), where Pose2Sim's filtering, marker
augmentation and kinematics look for them.

Persons are numbered from 1 (:func:`pose2sim_persons`): the track fed by the most 2D poses is P1,
and so on down, ties going to the track that starts first, then to the lower track id. The people
the cameras saw most are so the first persons, and a stray track (a bystander, a reflection seen
by two cameras) comes last; Pose2Sim's per-person settings (``participant_height`` ...) follow the
same P order. Pose2Sim 0.10's own triangulation numbers from P0 and ends the range at the last
frame (``_P0_0-99``); its next steps read every ``.trc`` in ``pose-3d/`` whatever the name.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from ...structures import Reconstruction, check_fps
from .trc import _write_track_trcs

__all__ = ["write_pose2sim_outputs", "pose2sim_persons"]

logger = logging.getLogger(__name__)


def write_pose2sim_outputs(
    rec: Reconstruction,
    project_dir: str | os.PathLike,
    fps: float,
    *,
    marker_names: str | Mapping[str, str] = "pose2sim",
) -> list[Path]:
    """Write every track's ``.trc`` into a Pose2Sim project's ``pose-3d/`` folder.

    Files are named ``<trial>_P<n>_<first>-<end>.trc`` (module docstring; ``n`` from
    :func:`pose2sim_persons`), y up, Pose2Sim's marker names. Other ``.trc`` files already in
    ``pose-3d/`` are left alone, with a warning: Pose2Sim's later steps read every ``.trc`` there.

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
        By person number (tracks without any point are skipped).

    Raises
    ------
    ValueError
        fps None, <= 0 or not finite; malformed tracks.

    Example
    -------
    >>> write_pose2sim_outputs(rec, "Demo_MultiPerson", fps=60)  # doctest: +SKIP
    [PosixPath('Demo_MultiPerson/pose-3d/Demo_MultiPerson_P1_0-100.trc'), ...]
    """
    fps = check_fps(fps, required=True)
    project = Path(project_dir)
    name = Path(os.path.realpath(project)).name
    out = project / "pose-3d"
    persons = pose2sim_persons(rec)
    written = _write_track_trcs(
        rec, lambda t: out / f"{name}_P{persons[int(t.id)]}_{int(t.frames[0])}-{int(t.frames[-1]) + 1}.trc", fps,
        marker_names=marker_names, order=sorted(persons, key=persons.get))
    others = sorted(set(out.glob("*.trc")) - set(written)) if out.is_dir() else []
    if others:
        logger.warning("%s also holds %d other .trc files (%s...), which Pose2Sim's next steps will read too",
                       out, len(others), others[0].name)
    return written


def pose2sim_persons(rec: Reconstruction) -> dict[int, int]:
    """Pose2Sim's person number of every track with a triangulated point, from 1 (module docstring).

    Returns
    -------
    dict of int to int
        ``{track id: n}``: most 2D poses assigned first, then the earlier first frame, then the
        lower id.

    Example
    -------
    >>> pose2sim_persons(rec)  # doctest: +SKIP
    {0: 1, 2: 2, 1: 3}
    """
    a = np.asarray(rec.assignments).reshape(-1, 4)
    fed = dict(zip(*np.unique(a[a[:, 3] >= 0, 3], return_counts=True)))
    tracks = [t for t in rec.tracks if np.any(np.isfinite(np.asarray(t.points, dtype=float)))]
    tracks.sort(key=lambda t: (-int(fed.get(int(t.id), 0)), int(t.frames[0]), int(t.id)))
    return {int(t.id): n for n, t in enumerate(tracks, start=1)}
