"""The camera images or videos that skeletons are drawn over.

Backgrounds (:class:`Backgrounds`) come from one image folder or one video per camera, matched to
the cameras by name (:func:`skeletrack.io.matching.match_folders`, as detection folders are) and to
frames by number:

- an image folder: frame ``f`` is the image whose file name's last number is ``f + frame_offset``
  (``cam01_000012.png``, ``00012.jpg``); when the names have no numbers, or repeat one, the images
  sorted by name are frames 0, 1, 2...;
- a video: frame ``f`` is the video's frame ``f + frame_offset`` (counted from 0).

An image of another size than the calibration's is scaled to it (calibrations are of the full
images), and a missing image leaves that camera's picture blank (dark grey).
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import cv2
import numpy as np

from ...errors import InputError
from ...io.matching import match_folders

__all__ = ["Backgrounds", "IMAGE_SUFFIXES", "VIDEO_SUFFIXES"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")

_NUMBER = re.compile(r"\d+")


def _image_index(folder: Path) -> dict[int, Path]:
    """Image number -> file of one camera's image folder (see the module docstring)."""
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    numbers = [(_NUMBER.findall(p.stem) or [None])[-1] for p in files]
    if files and None not in numbers and len(set(int(n) for n in numbers)) == len(files):
        return {int(n): p for n, p in zip(numbers, files)}
    return dict(enumerate(files))


class Backgrounds:
    """Background images per camera and frame, read from image folders or videos.

    Parameters
    ----------
    sources : mapping of camera name to path
        One image folder or video file per camera (cameras absent get blank pictures).
    frame_offset : int
        Image (or video frame) number = reconstruction frame + ``frame_offset``.

    A video is read forwards and re-positioned only on a jump, so reading frames in order costs
    one decode each. Use as a context manager, or call :meth:`close`, to release the videos.
    """

    def __init__(self, sources: Mapping[str, str | os.PathLike], *, frame_offset: int = 0):
        self.frame_offset = int(frame_offset)
        self._folders: dict[str, dict[int, Path]] = {}
        self._videos: dict[str, cv2.VideoCapture] = {}
        self._next: dict[str, int] = {}
        self.sources = {str(c): Path(p) for c, p in sources.items()}
        for cam, path in self.sources.items():
            if path.is_dir():
                self._folders[cam] = _image_index(path)
                if not self._folders[cam]:
                    raise InputError("no images (" + ", ".join(IMAGE_SUFFIXES) + ") in the folder", path)
            elif path.is_file():
                cap = cv2.VideoCapture(str(path))
                if not cap.isOpened():
                    raise InputError("cannot open the video", path)
                self._videos[cam] = cap
                self._next[cam] = 0
            else:
                raise InputError("background not found", path)

    @classmethod
    def from_path(cls, path: str | os.PathLike, camera_names: Sequence[str], *,
                  frame_offset: int = 0) -> "Backgrounds":
        """Backgrounds from a folder holding one image folder or one video per camera.

        The entries (sub-folders, and video files by their name without suffix) are matched to
        ``camera_names`` as detection folders are (``cam01/`` or ``cam01.mp4`` for ``cam_01``).
        With a single camera, ``path`` may also be that camera's video or image folder itself.

        Raises
        ------
        InputError
            When the path is missing, an entry matches no camera or several, or a single video or
            image folder is given for several cameras.
        """
        root = Path(path)
        names = [str(c) for c in camera_names]
        if not root.exists():
            raise InputError("background images or videos not found", root)
        if root.is_file() or (root.is_dir() and _image_index(root) and not _entries(root)):
            if len(names) != 1:
                raise InputError(f"one video or image folder for {len(names)} cameras; give a folder "
                                 "with one image folder or video per camera, or choose one camera", root)
            return cls({names[0]: root}, frame_offset=frame_offset)
        entries = _entries(root)
        if not entries:
            raise InputError("no image folders or videos (" + ", ".join(VIDEO_SUFFIXES) + ") in the folder", root)
        keys = {(p.name if p.is_dir() else p.stem): p for p in entries}
        matched = match_folders(names, list(keys), what="background")
        missing = [c for c in names if c not in set(matched.values())]
        if missing:
            log.info("no background for cameras %s: drawn on blank pictures", missing)
        return cls({cam: keys[key] for key, cam in matched.items()}, frame_offset=frame_offset)

    def get(self, camera: str, frame: int) -> np.ndarray | None:
        """(H, W, 3) uint8 BGR image of ``camera`` at ``frame``, or None when there is none."""
        index = int(frame) + self.frame_offset
        if camera in self._folders:
            path = self._folders[camera].get(index)
            if path is None:
                return None
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is None:
                raise InputError("cannot read the image", path)
            return img
        cap = self._videos.get(camera)
        if cap is None or index < 0:
            return None
        if self._next[camera] != index:
            cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, img = cap.read()
        self._next[camera] = index + 1 if ok else -1
        return img if ok else None

    def at(self, frame: int, camera_names: Iterable[str]) -> dict[str, np.ndarray | None]:
        """``{camera: image or None}`` at one frame (what :func:`render_grid` takes)."""
        return {c: self.get(c, frame) for c in camera_names}

    def close(self) -> None:
        for cap in self._videos.values():
            cap.release()
        self._videos.clear()

    def __enter__(self) -> "Backgrounds":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _entries(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir()
                  if not p.name.startswith(".")
                  and (p.is_dir() or (p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)))
