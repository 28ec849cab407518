"""Match detection folders (or keys) to calibrated camera names.

Names are compared as token sequences: split on anything that is not a letter or a digit and
between letters and digits, letters lower-cased, digit groups compared as integers, a trailing
``json`` token dropped from folder names. ``cam01_json`` -> ``(cam, 1)``, which matches camera
``cam_01``, ``cam1`` or ``CAM-001``; Panoptic's ``00_03`` -> ``(0, 3)`` matches
``pizza_00_03_json``. A folder matches a camera when the camera's tokens occur contiguously in
the folder's (or, failing any such camera, the folder's tokens occur in the camera's), so camera
``1`` matches ``cam1`` but not ``cam11``.
"""

from __future__ import annotations

import logging
import os
import re
from typing import TYPE_CHECKING, Iterable, Mapping, Sequence, TypeVar

from ..errors import InputError

if TYPE_CHECKING:
    from ..camera import Rig

__all__ = ["name_tokens", "match_folders", "match_rig"]

logger = logging.getLogger(__name__)
T = TypeVar("T")

_TOKEN = re.compile(r"[^\W\d_]+|\d+")


def name_tokens(name: str, *, folder: bool = False) -> tuple[str | int, ...]:
    """The token sequence of a camera or folder name.

    Parameters
    ----------
    name : str
    folder : bool
        Drop a trailing ``json`` token (OpenPose output folders are often ``<camera>_json``).

    Example
    -------
    >>> name_tokens("Cam01_json", folder=True)
    ('cam', 1)
    """
    tokens: list[str | int] = [int(t) if t.isdigit() else t.lower() for t in _TOKEN.findall(str(name))]
    if folder and len(tokens) > 1 and tokens[-1] == "json":
        tokens.pop()
    return tuple(tokens)


def _contains(haystack: tuple, needle: tuple) -> bool:
    n = len(needle)
    return n > 0 and any(haystack[i:i + n] == needle for i in range(len(haystack) - n + 1))


def match_folders(
    camera_names: Sequence[str], folder_names: Iterable[str], *, what: str = "folder"
) -> dict[str, str]:
    """Assign each folder to the camera it belongs to.

    A folder whose token sequence equals a camera's is that camera's; otherwise it belongs to the
    camera whose token sequence it contains; failing that, to the camera whose token sequence
    contains the folder's (Pose2Sim: folder ``cam01_json``, camera ``int_cam01_img``). Cameras
    without a folder are simply absent from the result (the caller logs them).

    Parameters
    ----------
    camera_names : sequence of str
        The calibration's camera names.
    folder_names : iterable of str
        Names of the per-camera detection folders (or of any per-camera keys).
    what : str
        What the names are, for messages (``"folder"``, ``"camera key"``).

    Returns
    -------
    dict of str to str
        ``{folder: camera}``, in the order of ``folder_names``.

    Raises
    ------
    InputError
        A folder matches no camera (the message lists the cameras); a folder matches several
        cameras, or several folders match one camera ("ambiguous").

    Example
    -------
    >>> match_folders(["cam_01", "cam_02"], ["cam02_json", "cam01_json"])
    {'cam02_json': 'cam_02', 'cam01_json': 'cam_01'}
    """
    cameras = [(str(c), name_tokens(c)) for c in camera_names]
    result: dict[str, str] = {}
    for folder in folder_names:
        folder = str(folder)
        ftok = name_tokens(folder, folder=True)
        hits = [c for c, ctok in cameras if ctok == ftok or (not ctok and c == folder)]
        if not hits:
            hits = [c for c, ctok in cameras if _contains(ftok, ctok)]
        if not hits:
            # Pose2Sim names cameras after their calibration folders ("int_cam01_img") and poses
            # after the videos ("cam01_json"): then the folder's tokens occur in the camera's.
            hits = [c for c, ctok in cameras if _contains(ctok, ftok)]
        if not hits:
            raise InputError(
                f"{what} {folder!r} matches no camera of the calibration; cameras: {[c for c, _ in cameras]}"
            )
        if len(hits) > 1:
            raise InputError(f"{what} {folder!r} is ambiguous: it matches cameras {hits}; rename it")
        result[folder] = hits[0]
    by_camera: dict[str, list[str]] = {}
    for folder, cam in result.items():
        by_camera.setdefault(cam, []).append(folder)
    for cam, folders in by_camera.items():
        if len(folders) > 1:
            raise InputError(f"ambiguous {what}s: {folders} all match camera {cam!r}; keep one")
    return result


def match_rig(rig: "Rig", inputs: Mapping[str, T], root: str | os.PathLike, *, what: str = "folder",
              missing: str = "detections") -> tuple["Rig", list[T]]:
    """The rig's cameras that have an input, in calibration order, with their inputs.

    Parameters
    ----------
    rig : Rig
    inputs : mapping name -> input
        The per-camera inputs (folders, files) by the name they give their camera, matched with
        :func:`match_folders`.
    root : path-like
        Where the inputs were found: named by a matching error and by the log line.
    what : str
        What an input is, for :func:`match_folders`'s errors.
    missing : str
        What a left-out camera lacks, for the log line.

    Returns
    -------
    (Rig, list)
        The cameras with an input and their inputs. Cameras without one are logged (one line) and
        left out.

    Raises
    ------
    InputError
        An input matches no camera or is ambiguous, against ``root``.
    """
    try:
        mapping = match_folders(rig.names, list(inputs), what=what)
    except InputError as e:
        raise InputError(e.message, root) from None
    by_camera = {cam: inputs[name] for name, cam in mapping.items()}
    used = [n for n in rig.names if n in by_camera]
    left_out = [n for n in rig.names if n not in by_camera]
    if left_out:
        logger.info("%s: %d cameras have no %s and are left out: %s", root, len(left_out), missing, left_out)
    return rig.subset(used), [by_camera[n] for n in used]
