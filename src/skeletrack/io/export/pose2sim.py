"""A Pose2Sim project's ``pose-3d/`` files.

Pose2Sim projects (:func:`write_pose2sim_outputs`): the ``.trc`` files go to
``PROJECT_DIR/pose-3d/<project>_P<id>_<first>-<last>.trc``, Pose2Sim's multi-person naming
(``<project>`` the folder's name, ``<id>`` the track id, ``<first>-<last>`` its first and last
input frame), where Pose2Sim's filtering, marker augmentation and kinematics look for them.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Mapping

from ...structures import Reconstruction, check_fps
from .trc import _write_track_trcs

__all__ = ["write_pose2sim_outputs"]

logger = logging.getLogger(__name__)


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
