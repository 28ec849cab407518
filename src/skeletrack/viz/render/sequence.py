"""Sequences of pictures: an MP4 video (written atomically) or a folder of PNG files."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import cv2
import numpy as np

from ...camera import Rig
from ...io._util import discard_file, replace_file
from ...structures import Reconstruction, check_fps
from .backgrounds import Backgrounds
from .drawing import _check_camera, _check_frames, _grid, _render

__all__ = ["render_sequence"]


class _Sink:
    """Writes pictures to an MP4 file (atomically) or to a folder of PNG files."""

    def __init__(self, out: Path, fps: float):
        self.out = out
        self.fps = fps
        self.video = out.suffix.lower() == ".mp4"
        self.written: list[Path] = []
        self._writer = None
        self._tmp: str | None = None
        self._size: tuple[int, int] | None = None
        if self.video:
            out.parent.mkdir(parents=True, exist_ok=True)
        else:
            out.mkdir(parents=True, exist_ok=True)

    def write(self, frame: int, picture: np.ndarray) -> None:
        if not self.video:
            path = self.out / f"frame_{frame:06d}.png"
            if not cv2.imwrite(str(path), picture):
                raise OSError(f"{path}: cannot write the PNG file")
            self.written.append(path)
            return
        if self._writer is None:
            h, w = picture.shape[:2]
            self._size = (w + w % 2, h + h % 2)  # even sizes: most players and encoders need them
            fd, self._tmp = tempfile.mkstemp(prefix=f".{self.out.stem}.", suffix=".mp4", dir=self.out.parent)
            os.close(fd)
            self._writer = cv2.VideoWriter(self._tmp, cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self._size)
            if not self._writer.isOpened():
                raise OSError(f"{self.out}: OpenCV cannot write MP4 (mp4v) here; give a folder to write PNG files")
        w, h = self._size
        if picture.shape[:2] != (h, w):
            ph, pw = picture.shape[:2]
            if ph <= h and pw <= w:
                picture = np.pad(picture, ((0, h - ph), (0, w - pw), (0, 0)))
            else:
                picture = cv2.resize(picture, (w, h), interpolation=cv2.INTER_AREA)
        self._writer.write(np.ascontiguousarray(picture))

    def close(self, ok: bool) -> list[Path]:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._tmp is not None:
            if ok:
                replace_file(self._tmp, self.out)
                self.written.append(self.out)
            else:
                discard_file(self._tmp)
            self._tmp = None
        return self.written


def _outputs(out: Path, cameras: Sequence[str] | None) -> list[Path]:
    """One output per camera: ``name_<camera>.mp4`` or ``folder/<camera>/``; else ``out`` itself."""
    if cameras is None:
        return [out]
    if out.suffix.lower() == ".mp4":
        return [out.with_name(f"{out.stem}_{c}{out.suffix}") for c in cameras]
    return [out / c for c in cameras]


def render_sequence(rec: Reconstruction, rig: Rig, out: str | os.PathLike, frames: Iterable[int] | None = None,
                    grid: bool = True, camera: str | int | None = None,
                    images: str | os.PathLike | Mapping[str, str | os.PathLike] | Backgrounds | None = None,
                    fps: float | None = None, *, width: int | None = None, frame_offset: int = 0,
                    on_frame: Callable[[int], None] | None = None) -> list[Path]:
    """Render frames to an MP4 video or to a folder of PNG files.

    Parameters
    ----------
    rec : Reconstruction
    rig : Rig
    out : path
        ``*.mp4``: one video (mp4v codec); any other path without a suffix: a folder of
        ``frame_000012.png`` files (frame numbers in the names), created when missing.
    frames : iterable of int, optional
        Frame numbers of ``rec.frames`` to render, in the order given; default all.
    grid : bool
        Without ``camera``: ``True`` renders the grid of all cameras (:func:`render_grid`);
        ``False`` one output per camera (``out_<camera>.mp4`` or ``out/<camera>/``).
    camera : str or int, optional
        Render this camera alone (``grid`` is then ignored).
    images : path, mapping or Backgrounds, optional
        Backgrounds: a folder of one image folder or video per camera (matched by name, see
        :meth:`Backgrounds.from_path`), with one camera its video or image folder itself, a mapping
        camera name -> folder or video, or a :class:`Backgrounds`. Default: blank pictures.
    fps : float, optional
        Video frame rate; default ``rec.fps``, else 30.
    width : int, optional
        Width of each camera's picture in pixels; default 640 in a grid, else the camera's width.
    frame_offset : int
        Background image (or video frame) number = frame + ``frame_offset`` (a
        :class:`Backgrounds` given as ``images`` keeps its own).
    on_frame : callable(int), optional
        Called after each frame is written (progress bars).

    Returns
    -------
    list of Path
        The video files written, or the PNG files.

    Raises
    ------
    InputError
        Unknown camera, frames not in the reconstruction, backgrounds that cannot be matched or read.
    ValueError
        An output path with a suffix other than ``.mp4``.
    OSError
        When a file cannot be written (an MP4 file is written atomically: never half).
    """
    out = Path(out)
    if out.suffix and out.suffix.lower() != ".mp4":
        raise ValueError(f"out must be a .mp4 file or a folder for PNG files; got {str(out)!r}")
    frames = _check_frames(rec, frames)
    if camera is not None:
        views = [_check_camera(rig, camera).name]
    else:
        views = list(rig.names)
    per_camera = camera is None and not grid
    fps = check_fps(fps or rec.fps or 30.0)
    own = not isinstance(images, Backgrounds) and images is not None
    if images is None or isinstance(images, Backgrounds):
        backgrounds = images
    elif isinstance(images, Mapping):
        backgrounds = Backgrounds(images, frame_offset=frame_offset)
    else:
        backgrounds = Backgrounds.from_path(images, views, frame_offset=frame_offset)
    targets = _outputs(out, views if per_camera else None)
    sinks = [_Sink(t, fps) for t in targets]
    ok = False
    skeletons = rec.by_frame()  # frames and cameras are checked above, once
    cams = {name: _check_camera(rig, name) for name in views}
    columns = int(math.ceil(math.sqrt(len(rig))))
    try:
        for f in frames:
            if camera is None and grid:
                imgs = backgrounds.at(f, views) if backgrounds is not None else None  # keyed by rig names
                sinks[0].write(f, _grid(rec, rig, f, skeletons[f], dict(imgs or {}), width or 640, columns))
            else:
                for sink, name in zip(sinks, views):
                    bg = backgrounds.get(name, f) if backgrounds is not None else None
                    sink.write(f, _render(rec, cams[name], skeletons[f], bg, width))
            if on_frame is not None:
                on_frame(f)
        ok = True
    finally:
        written = [p for s in sinks for p in s.close(ok)]
        if own and backgrounds is not None:
            backgrounds.close()
    return written
