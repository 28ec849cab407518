"""Pose2Sim sessions, participants and trials: what a trial's inputs are, found as Pose2Sim finds them.

A Pose2Sim session nests participants and trials, each with a ``Config.toml``::

    S00_Demo_Session/
        Config.toml                     # session: [project] frame_rate, [pose] pose_model ...
        S00_Calibration/Calib_*.toml    # any folder whose name contains "calib"
        S00_P01_Participant/
            Config.toml                 # participant: overrides the keys it sets
            S00_P01_T02_Trial/
                Config.toml             # trial: overrides again
                pose/cam01_json/...     # (pose-sync/ when Pose2Sim synchronised them)
                videos/cam01.mp4 ...    # read for frame_rate = 'auto'

A single trial (``calibration/``, ``pose/`` and an optional ``Config.toml`` in one folder) is a
session of one. Rules, each from Pose2Sim 0.10 unless said otherwise:

- **trial**: a folder holding ``pose/`` (or ``pose-sync/``). A session or participant folder stands
  for every trial below it (:func:`find_trials`), less ``[project] exclude_from_batch``.
- **configuration chain**: the trial's ``Config.toml`` and those of the folders above it, as long
  as each holds one; merged table by table, the deeper file winning (:func:`read_config_chain`).
  Pose2Sim 0.10 merges two levels; the session -> participant -> trial layout of its demo session
  needs three. The top folder of the chain is the session.
- **calibration**: a folder whose name contains "calib" (any case), looked for in the trial, then
  in each folder above it up to the session, the nearest winning (Pose2Sim looks in the session
  only); in it, one ``.toml`` (names starting with "calib" preferred; several others are an error,
  where Pose2Sim takes the newest), or EasyMocap's ``intri.yml`` + ``extri.yml``, which skeletrack
  reads itself. Files Pose2Sim still has to convert (Qualisys ``.qca.txt``...) are an error naming
  the Pose2Sim step that converts them (:func:`find_calibration`).
- **frame rate**: ``[project] frame_rate``, a number, or ``'auto'`` (also when absent): the rate of
  the first readable video in the trial's ``videos/``; without one, 30 fps with a WARNING, as
  Pose2Sim 0.10's triangulation does (:func:`project_frame_rate`).
- **frame range**: ``[project] frame_range = [start, end]``, frames start..end-1 by their number in
  the file names; ``[]``, ``'all'``, ``'auto'`` or absent: every frame.
- **pose model**: ``[pose] pose_model``, one of :data:`POSE_MODELS` (Pose2Sim's aliases
  ``Body_with_feet``, ``Whole_body``, ``Body`` included), case-insensitive; any other is an error
  naming it.
"""

from __future__ import annotations

import logging
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..structures import FrameRate

__all__ = ["POSE_MODELS", "FALLBACK_FPS", "FrameRate", "Pose2SimTrial", "find_trials", "read_config_chain",
           "find_calibration", "project_frame_rate", "read_trial"]

logger = logging.getLogger(__name__)

CONFIG = "Config.toml"
#: Pose2Sim's ``pose_model`` names (upper case) -> skeletrack layouts.
POSE_MODELS: dict[str, str] = {
    "HALPE_26": "halpe26", "BODY_WITH_FEET": "halpe26",
    "COCO_133": "coco133", "WHOLE_BODY": "coco133",
    "COCO_17": "coco17", "BODY": "coco17",
    "BODY_25B": "body25b", "BODY_25": "body25",
}
#: The rate Pose2Sim 0.10's triangulation assumes when ``'auto'`` finds no readable video.
FALLBACK_FPS = 30.0
#: Video file extensions looked at for ``frame_rate = 'auto'``.
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv", ".flv")
# The files Pose2Sim's calibration step converts, by what it converts them from.
_CONVERTED = (("*.qca.txt", "qualisys"), ("*.xcp", "vicon"), ("*.pickle", "opencap"), ("*.calib", "biocv"))
_POSE_DIRS = ("pose-sync", "pose")



@dataclass(frozen=True)
class Pose2SimTrial:
    """What a Pose2Sim trial folder holds, and where each piece was found.

    Attributes
    ----------
    trial : Path
        The trial folder.
    session : Path
        The top folder of the configuration chain (the trial itself when it has no ``Config.toml``).
    configs : tuple of Path
        The ``Config.toml`` files merged, from the session down to the trial.
    config : dict
        Their merged content (deeper files win).
    calibration : Path
        A ``.toml`` file, or a folder holding ``intri.yml`` + ``extri.yml``.
    pose : Path
        The folder of per-camera 2D pose folders (``pose-sync/`` if present, else ``pose/``).
    skeleton : str or None
        The skeletrack layout of ``[pose] pose_model``; None when the chain does not set it.
    frame_range : (int, int) or None
        Frames ``start..end-1``; None for every frame.
    sources : dict of str to str
        For ``"skeleton"`` and ``"frame_range"``: the setting as written and the file.
    """

    trial: Path
    session: Path
    configs: tuple[Path, ...]
    config: dict = field(repr=False)
    calibration: Path
    pose: Path
    skeleton: str | None
    frame_range: tuple[int, int] | None
    sources: dict[str, str] = field(default_factory=dict)


def _load_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid TOML ({exc})", path) from None
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror})", path) from None


def _merge(base: dict, deeper: dict, origin: dict, path: Path, prefix: tuple = ()) -> None:
    """Merge ``deeper`` into ``base`` table by table, recording in ``origin`` the file of each key."""
    for key, value in deeper.items():
        if isinstance(value, dict):
            if not isinstance(base.get(key), dict):
                base[key] = {}
            _merge(base[key], value, origin, path, prefix + (key,))
        else:
            base[key] = value
            origin[prefix + (key,)] = path


def _chain(folder: Path) -> list[Path]:
    """The Config.toml files of ``folder`` and the folders above it while each has one, top first."""
    chain = []
    here = folder
    while (here / CONFIG).is_file():
        chain.append(here / CONFIG)
        if here.parent == here:
            break
        here = here.parent
    return chain[::-1]


def read_config_chain(folder: str | os.PathLike) -> tuple[dict, dict[tuple[str, ...], Path], tuple[Path, ...]]:
    """The merged ``Config.toml`` chain of a trial (or any folder of a session).

    Returns
    -------
    (config, origin, files)
        The merged tables; for each key path (``("project", "frame_rate")``), the file that set it;
        the files, session first.

    Raises
    ------
    InputError
        A file that is not valid TOML.
    """
    files = _chain(Path(folder).resolve())
    config: dict = {}
    origin: dict[tuple[str, ...], Path] = {}
    for path in files:
        _merge(config, _load_toml(path), origin, path)
    return config, origin, tuple(files)


def _pose_dir(folder: Path) -> Path | None:
    return next((folder / d for d in _POSE_DIRS if (folder / d).is_dir()), None)


def find_trials(path: str | os.PathLike) -> list[Path]:
    """The trial folders a path stands for: itself if it is a trial, else every trial below it.

    A trial holds ``pose/`` (or ``pose-sync/``). Below a session, calibration folders and the
    folders of trials are not searched; folders with a ``Config.toml`` but no ``pose/`` are skipped
    with a WARNING; trials named in ``[project] exclude_from_batch`` (by name, or by a path such as
    ``participant/trial``, which the trial's path ends with) are left out, logged at INFO.

    Returns
    -------
    list of Path
        Sorted by path.

    Raises
    ------
    InputError
        A missing folder, or one with no trial.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError("folder not found" if not root.exists() else "expected a folder (a Pose2Sim trial or "
                         "session); got a file", root)
    if _pose_dir(root) is not None:
        return [root]
    config, _, _ = read_config_chain(root)
    # Entries are trial names or paths ('participant/trial'): a trial whose path ends with one is out.
    excluded = [Path(str(e).strip("/")).parts for e in (config.get("project", {}).get("exclude_from_batch") or [])]
    trials = []
    for here, dirs, files in os.walk(root):
        here_p = Path(here)
        # Not into calibration folders (their image folders can be large), unless one is a trial.
        dirs[:] = sorted(d for d in dirs if not d.startswith(".")
                         and ("calib" not in d.lower() or _pose_dir(here_p / d) is not None))
        if here_p == root:
            continue
        if _pose_dir(here_p) is not None:
            dirs[:] = []
            if any(parts and here_p.parts[-len(parts):] == parts for parts in excluded):
                logger.info("%s: in [project] exclude_from_batch; skipped", here_p)
            else:
                trials.append(here_p)
        elif CONFIG in files and not any((here_p / d / CONFIG).is_file() for d in dirs):
            logger.warning("%s: a trial's Config.toml but no pose/ folder; skipped", here_p)
    if not trials:
        raise InputError("no Pose2Sim trial here or below: a trial is a folder holding pose/<camera>_json/", root)
    return sorted(trials)


def find_calibration(trial: str | os.PathLike, session: str | os.PathLike | None = None) -> Path:
    """The calibration of a trial: a "calib" folder in it or above it, up to ``session``.

    Parameters
    ----------
    trial : path-like
    session : path-like, optional
        The highest folder searched (default: the top of the trial's configuration chain, or the
        trial itself).

    Returns
    -------
    Path
        The ``.toml`` file, or the folder holding ``intri.yml`` + ``extri.yml``.

    Raises
    ------
    InputError
        No calibration folder; several at the nearest level; a folder without a calibration, or
        with only files Pose2Sim's calibration step converts (the message names that step).
    """
    here = Path(trial).resolve()
    if session is None:
        files = _chain(here)
        session = files[0].parent if files else here
    top = Path(session).resolve()
    while True:
        found = sorted(d for d in here.iterdir() if d.is_dir() and "calib" in d.name.lower()) if here.is_dir() else []
        if len(found) > 1:
            raise InputError(f"several calibration folders ({', '.join(d.name for d in found)}); "
                             "pass the calibration with --calibration", here)
        if found:
            return _calibration_in(found[0])
        if here == top or here.parent == here or top not in here.parents:
            break
        here = here.parent
    where = "the trial" if top == Path(trial).resolve() else f"the trial or the folders above it up to {top.name}"
    raise InputError(f"no calibration folder (a folder whose name contains 'calib') in {where}", trial)


def _calibration_in(folder: Path) -> Path:
    tomls = sorted(folder.glob("*.toml"))
    preferred = [p for p in tomls if p.name.lower().startswith("calib")]
    tomls = preferred or tomls
    if len(tomls) > 1:
        raise InputError(f"several calibration files ({', '.join(p.name for p in tomls)}); "
                         "pass one with --calibration", folder)
    if tomls:
        return tomls[0]
    if any((folder / f"intri{ext}").is_file() and (folder / f"extri{ext}").is_file() for ext in (".yml", ".yaml")):
        return folder
    for pattern, kind in _CONVERTED:
        inputs = sorted(folder.glob(pattern))
        if inputs:
            raise InputError(f"{inputs[0].name} is a {kind} calibration that Pose2Sim converts but skeletrack does "
                             "not read: run Pose2Sim's calibration step (Pose2Sim.calibration() with [calibration] "
                             f"calibration_type = 'convert', convert_from = '{kind}'), which writes "
                             f"Calib_{kind}.toml here, or pass --calibration", folder)
    if (folder / "intrinsics").is_dir() or (folder / "extrinsics").is_dir():
        raise InputError("no .toml calibration, only intrinsics/ and extrinsics/ images: run Pose2Sim's calibration "
                         "step (Pose2Sim.calibration() with [calibration] calibration_type = 'calculate'), or pass "
                         "--calibration", folder)
    raise InputError("no calibration file (.toml, or intri.yml + extri.yml) in the calibration folder", folder)


def _setting(origin: dict, keys: tuple[str, ...], value: Any) -> str:
    path = origin.get(keys)
    return f"{keys[-1]} = {value!r}" + (f" in {path}" if path else "")


def project_frame_rate(trial: str | os.PathLike) -> FrameRate:
    """The frame rate of a Pose2Sim trial, and where it comes from.

    ``[project] frame_rate`` of the configuration chain when it is a number; for ``'auto'``, also
    when absent (Pose2Sim's default), the rate OpenCV reads from the first readable video in the
    trial's ``videos/`` (not rounded, where Pose2Sim rounds it); without one, :data:`FALLBACK_FPS`
    with a WARNING naming it, as Pose2Sim 0.10's triangulation does.

    Returns
    -------
    FrameRate
        ``(hz, source)``.

    Raises
    ------
    InputError
        A ``Config.toml`` that is not valid TOML, or a ``frame_rate`` that is neither a positive
        number nor ``'auto'`` (naming the file that sets it).

    Example
    -------
    >>> project_frame_rate("S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2")  # doctest: +SKIP
    FrameRate(hz=60.0, source='frame_rate = 60 in .../S00_Demo_Session/Config.toml')
    """
    folder = Path(trial)
    config, origin, _ = read_config_chain(folder)
    keys = ("project", "frame_rate")
    rate = config.get("project", {}).get("frame_rate", "auto")
    if isinstance(rate, str) and rate.strip().lower() == "auto":
        said = (_setting(origin, keys, rate) if keys in origin
                else "no [project] frame_rate (Pose2Sim's default: 'auto')")
        video = _video_rate(folder / "videos")
        if video is not None:
            return FrameRate(video[0], f"{video[1]} ({said})")
        logger.warning("%s: frame rate assumed %g fps, as Pose2Sim 0.10 assumes: %s and no readable video in videos/ "
                       "(set [project] frame_rate, or pass --fps)", folder, FALLBACK_FPS, said)
        return FrameRate(FALLBACK_FPS, f"assumed, as Pose2Sim 0.10 does ({said}, no readable video in videos/)",
                         assumed=True)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate < float("inf"):
        raise InputError(f"[project] frame_rate must be a positive number or 'auto'; got {rate!r}",
                         origin.get(keys, folder / CONFIG))
    return FrameRate(float(rate), _setting(origin, keys, rate))


def _video_rate(videos: Path) -> tuple[float, Path] | None:
    """(fps, file) of the first video OpenCV opens, reads a frame of, and gives a rate for."""
    if not videos.is_dir():
        return None
    import cv2

    for path in sorted(p for p in videos.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES):
        cap = cv2.VideoCapture(str(path))
        try:
            ok = cap.isOpened() and cap.read()[0]
            fps = float(cap.get(cv2.CAP_PROP_FPS)) if ok else 0.0
        finally:
            cap.release()
        if ok and 0 < fps < 10_000:
            return fps, path
        logger.info("%s: not a readable video (frame rate %g); trying the next", path, fps)
    return None


def _frame_range(config: dict, origin: dict) -> tuple[tuple[int, int] | None, str | None]:
    keys = ("project", "frame_range")
    value = config.get("project", {}).get("frame_range", "auto")
    if value in ([], "all", "auto"):
        return None, None
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, int) and not isinstance(v, bool) for v in value) and 0 <= value[0] < value[1])
    if not ok:
        raise InputError("[project] frame_range must be [start, end] with 0 <= start < end (frames start..end-1), "
                         f"or [] for all; got {value!r}", origin.get(keys))
    return (value[0], value[1]), _setting(origin, keys, value)


def _pose_model(config: dict, origin: dict) -> tuple[str | None, str | None]:
    keys = ("pose", "pose_model")
    value = config.get("pose", {}).get("pose_model")
    if value is None:
        return None, None
    name = POSE_MODELS.get(str(value).strip().upper())
    if name is None:
        known = "HALPE_26 (Body_with_feet), COCO_133 (Whole_body), COCO_17 (Body), BODY_25B, BODY_25"
        raise InputError(f"[pose] pose_model = {value!r}: skeletrack has no such skeleton; it reads {known} "
                         "(--skeleton overrides the file)", origin.get(keys))
    return name, _setting(origin, keys, value)


def read_trial(trial: str | os.PathLike, *, pose_model: bool = True) -> Pose2SimTrial:
    """Find a Pose2Sim trial's inputs as Pose2Sim does (module docstring).

    Parameters
    ----------
    trial : path-like
        A trial folder (holding ``pose/``).
    pose_model : bool
        Read ``[pose] pose_model`` (False: leave ``skeleton`` None, as when ``--skeleton`` replaces
        it, and accept any value).

    Returns
    -------
    Pose2SimTrial

    Raises
    ------
    InputError
        A missing folder or ``pose/``; a configuration file that is not valid TOML, or an invalid
        ``frame_range`` or ``pose_model`` (naming the file that sets it); any error of
        :func:`find_calibration`.

    Example
    -------
    >>> t = read_trial("S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2")  # doctest: +SKIP
    >>> t.calibration.name, t.skeleton, t.sources["skeleton"]  # doctest: +SKIP
    ('Calib_qualisys.toml', 'body25b', "pose_model = 'BODY_25B' in .../S00_Demo_Session/Config.toml")
    """
    folder = Path(trial)
    if not folder.is_dir():
        raise InputError("project folder not found", folder)
    pose = _pose_dir(folder)
    if pose is None:
        raise InputError("a Pose2Sim trial needs a pose/ folder of <camera>_json subfolders", folder)
    config, origin, files = read_config_chain(folder)
    session = files[0].parent if files else folder.resolve()
    calibration = find_calibration(folder, session)
    skeleton, skeleton_from = _pose_model(config, origin) if pose_model else (None, None)
    frames, frames_from = _frame_range(config, origin)
    sources = {k: v for k, v in (("skeleton", skeleton_from), ("frame_range", frames_from)) if v}
    logger.info("%s: calibration %s, poses %s, configuration %s", folder, calibration, pose.name,
                " <- ".join(str(p) for p in files) or "none")
    return Pose2SimTrial(folder, session, files, config, calibration, pose, skeleton, frames, sources)
