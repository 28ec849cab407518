"""Skeletons drawn into one camera's picture, and the grid of all cameras.

Every track's 3D skeleton at a frame is projected into a camera (lens distortion applied, so it
lies over the original images) and drawn as bones and joints in the track's colour
(:func:`track_color`), with its id beside the head. Bones of the body's left side are drawn in a
lighter tint of that colour, so that a left/right swap shows. Images are ``(H, W, 3) uint8`` in
OpenCV's BGR order: ``cv2.imwrite`` writes them as they are.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping, Sequence

import cv2
import numpy as np

from ...camera import Camera, Rig
from ...errors import InputError
from ...skeleton import Skeleton
from ...structures import Reconstruction

__all__ = ["PALETTE", "BACKGROUND_BGR", "track_color", "render_frame", "render_grid"]

#: Track colours, RGB 0-255: distinct on a dark image and on white paper (no grey, no black).
PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (170, 80, 220), (70, 200, 210),
    (240, 50, 230), (190, 175, 0), (0, 150, 140), (190, 120, 70), (140, 200, 40), (255, 120, 170),
)

#: Colour of a blank picture, BGR.
BACKGROUND_BGR = (40, 40, 40)

# A joint whose undistorted projection lies further than this fraction of the image outside it is
# not drawn: far outside the calibrated area a distortion polynomial folds points back inside.
_OUTSIDE_FRACTION = 0.5
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_LABEL_BAND_BGR = (20, 20, 20)


def track_color(track_id: int) -> tuple[int, int, int]:
    """The colour of a track, RGB 0-255, the same in every picture (ids 12 apart share it).

    Example
    -------
    >>> track_color(0)
    (230, 25, 75)
    """
    return PALETTE[int(track_id) % len(PALETTE)]


def _bgr(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    return (int(rgb[2]), int(rgb[1]), int(rgb[0]))


def _lighter(bgr: tuple[int, int, int], amount: float = 0.45) -> tuple[int, int, int]:
    return tuple(int(round(c + amount * (255 - c))) for c in bgr)  # type: ignore[return-value]


def _left_bones(skeleton: Skeleton) -> np.ndarray:
    """(B,) bool: bones whose both ends are joints of the left side (``LShoulder``...)."""
    left = np.array([n[:1] == "L" and n[1:2].isupper() for n in skeleton.joints])
    b = skeleton.bone_array
    return left[b[:, 0]] & left[b[:, 1]] if len(b) else np.zeros(0, dtype=bool)


# ----- argument checks ----------------------------------------------------------------------
def _check_camera(rig: Rig, camera: str | int | Camera) -> Camera:
    if isinstance(camera, Camera):
        return camera
    if isinstance(camera, (int, np.integer)) and not isinstance(camera, bool):
        if not 0 <= int(camera) < len(rig):
            raise InputError(f"camera index {int(camera)} is out of range; the rig has {len(rig)} cameras")
        return rig[int(camera)]
    if str(camera) not in rig.names:
        raise InputError(f"camera {str(camera)!r} is not in the calibration; cameras: {', '.join(rig.names)}")
    return rig[str(camera)]


def _frame_range_text(frames: Sequence[int]) -> str:
    if not frames:
        return "none"
    return f"{min(frames)}..{max(frames)}" if len(frames) > 1 else str(frames[0])


def _check_frame(rec: Reconstruction, frame: int) -> int:
    frame = int(frame)
    if frame not in set(rec.frames):
        raise InputError(f"frame {frame} is not in the reconstruction (frames {_frame_range_text(rec.frames)})")
    return frame


def _check_frames(rec: Reconstruction, frames: Iterable[int] | None) -> list[int]:
    if frames is None:
        frames = list(rec.frames)
    else:
        frames = [int(f) for f in frames]
        known = set(rec.frames)
        missing = [f for f in frames if f not in known]
        if missing:
            raise InputError(f"frames {missing[:5]}{'...' if len(missing) > 5 else ''} are not in the "
                             f"reconstruction (frames {_frame_range_text(rec.frames)})")
    if not frames:
        raise InputError("no frame to render: the reconstruction has none")
    return frames


def _check_image(image: np.ndarray, what: str) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.shape[0] == 0 or img.shape[1] == 0:
        raise InputError(f"{what} must be an (H, W, 3) image; got shape {img.shape}")
    if img.shape[2] == 4:
        img = img[..., :3]
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and np.nanmax(img) <= 1.0:
            img = img * 255.0
        img = np.clip(np.nan_to_num(img), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def _camera_size(cam: Camera, image: np.ndarray | None) -> tuple[int, int]:
    """Width and height of the camera's picture: the calibration's, else the image's, else 2 c."""
    w, h = cam.size
    if w > 0 and h > 0:
        return w, h
    if image is not None:
        return int(image.shape[1]), int(image.shape[0])
    w, h = int(round(2 * cam.K[0, 2])), int(round(2 * cam.K[1, 2]))
    if w <= 0 or h <= 0:
        raise InputError(f"camera {cam.name!r} has no image size; give a background image")
    return w, h


# ----- drawing --------------------------------------------------------------------------------
def _project(cam: Camera, points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(K, J, 3) metres -> (K, J, 2) px in the camera's distorted image; NaN where not drawable."""
    uv = cam.project(points)
    w, h = size
    mx, my = _OUTSIDE_FRACTION * w, _OUTSIDE_FRACTION * h
    if cam.has_distortion:
        und = cam.project(points, distort=False)
        near = ((und[..., 0] >= -mx) & (und[..., 0] <= w + mx) & (und[..., 1] >= -my) & (und[..., 1] <= h + my))
        uv[~near] = np.nan
    return uv


def _style(width: int, height: int) -> dict:
    """Line width, joint radius and font scale for a picture of this size (readable at 640 px)."""
    s = max(width, height) / 1000.0
    return {
        "line": max(2, int(round(3 * s))),
        "radius": max(2.5, 3.6 * s),
        "font": max(0.65, 1.0 * s),
        "text": max(2, int(round(2.4 * s))),
    }


def _put_text(canvas: np.ndarray, text: str, org: tuple[int, int], scale: float, color, thickness: int,
              *, outline=(0, 0, 0)) -> None:
    """Text with a dark outline, kept inside the picture (``org`` is the bottom-left corner)."""
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    h, w = canvas.shape[:2]
    x = int(min(max(org[0], 2), max(w - tw - 2, 2)))
    y = int(min(max(org[1], th + 2), max(h - base - 2, th + 2)))
    cv2.putText(canvas, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, outline, thickness + 2, cv2.LINE_AA)
    cv2.putText(canvas, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, color, thickness, cv2.LINE_AA)


def _fixed(uv: np.ndarray) -> tuple[int, int]:
    # Sub-pixel fixed point; clipped so that far-away points cannot overflow OpenCV's int32.
    p = np.clip(np.round(uv * (1 << _SHIFT)), -(1 << 26), 1 << 26)
    return int(p[0]), int(p[1])


def _overlaps(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _draw_skeletons(canvas: np.ndarray, skeleton: Skeleton, ids: np.ndarray, uv: np.ndarray,
                    keep_out: tuple[int, int, int, int] | None = None) -> None:
    """Draw (K, J, 2) px skeletons of ``ids`` onto ``canvas`` in place.

    ``keep_out`` is a box (x0, y0, x1, y1) that no id label may cover (a grid tile's name band).
    """
    h, w = canvas.shape[:2]
    st = _style(w, h)
    bones = skeleton.bone_array
    left = _left_bones(skeleton)
    rect = (0, 0, w, h)
    labels: list[tuple[int, int, int, int]] = [keep_out] if keep_out else []  # boxes taken so far
    for k in np.argsort(ids, kind="stable"):
        color = _bgr(track_color(int(ids[k])))
        light = _lighter(color)
        pts = uv[k]
        ok = np.all(np.isfinite(pts), axis=1)
        if not ok.any():
            continue
        # A distant person drawn with full-size dots is a blob: scale with the skeleton's size.
        extent = float(np.max(np.ptp(pts[ok], axis=0))) if ok.sum() > 1 else 0.0
        line = int(np.clip(round(0.018 * extent), 1, st["line"]))
        radius = int(round(np.clip(0.03 * extent, 1.0, st["radius"]) * (1 << _SHIFT)))
        for (a, b), is_left in zip(bones.tolist(), left.tolist()):
            if not (ok[a] and ok[b]):
                continue
            # clipLine keeps long bones that leave the picture from wrapping int coordinates.
            inside, _, _ = cv2.clipLine(rect, tuple(int(v) for v in np.clip(pts[a], -1e6, 1e6)),
                                        tuple(int(v) for v in np.clip(pts[b], -1e6, 1e6)))
            if not inside:
                continue
            cv2.line(canvas, _fixed(pts[a]), _fixed(pts[b]), light if is_left else color, line,
                     cv2.LINE_AA, _SHIFT)
        inside = ok & (pts[:, 0] > -st["radius"]) & (pts[:, 0] < w + st["radius"]) \
            & (pts[:, 1] > -st["radius"]) & (pts[:, 1] < h + st["radius"])
        for j in np.flatnonzero(inside):
            cv2.circle(canvas, _fixed(pts[j]), radius, color, -1, cv2.LINE_AA, _SHIFT)
            if radius >= 2.5 * (1 << _SHIFT):  # a dark rim separates dots; on tiny ones it is all there is
                cv2.circle(canvas, _fixed(pts[j]), radius, (0, 0, 0), 1, cv2.LINE_AA, _SHIFT)
        if inside.any():
            top = pts[inside][np.argmin(pts[inside][:, 1])]
            label = str(int(ids[k]))
            font = float(np.clip(extent / 110.0, 0.5, st["font"]))  # no id larger than its person
            thick = max(1, min(st["text"], int(round(2.4 * font))))
            (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, font, thick)
            x = int(min(max(top[0] - tw / 2, 2), max(w - tw - 2, 2)))
            y = int(min(max(top[1] - 2.5 * radius / (1 << _SHIFT) - 2, th + 2), h - 4))
            for step in range(6):  # move an id off the ones already placed (people side by side)
                box = (x - 2, y - th - 2, x + tw + 2, y + 2)
                hit = [b for b in labels if _overlaps(box, b)]
                if not hit:
                    break
                # Up while there is room, else below what it hit (the top edge, a tile's name).
                y = y - th - 4 if y - 2 * th - 6 > 0 and step < 3 else max(b[3] for b in hit) + th + 4
            labels.append((x - 2, y - th - 2, x + tw + 2, y + 2))
            _put_text(canvas, label, (x, y), font, _lighter(color, 0.25), thick)


def _output_size(size: tuple[int, int], width: int | None) -> tuple[int, int]:
    w, h = size
    if width is None:
        return w, h
    width = int(width)
    if width <= 0:
        raise ValueError(f"width must be a positive number of pixels; got {width}")
    return width, max(1, int(round(h * width / w)))


def render_frame(rec: Reconstruction, rig: Rig, frame: int, camera: str | int, image: np.ndarray | None = None,
                 *, width: int | None = None) -> np.ndarray:
    """Every track's skeleton at one frame, projected into one camera.

    Parameters
    ----------
    rec : Reconstruction
    rig : Rig
        The calibration the reconstruction was made with (cameras matched by name).
    frame : int
        A frame number of ``rec.frames``.
    camera : str or int
        Camera name (or index in ``rig``).
    image : (H, W, 3) uint8 BGR, optional
        The camera's image at that frame (grey or BGRA accepted); scaled to the calibration's size
        when it differs. Default: a blank dark-grey picture of the camera's size.
    width : int, optional
        Width of the result in pixels (height in proportion); default the camera's width. Lines
        and text are drawn at the output size, so a small picture stays readable.

    Returns
    -------
    (H, W, 3) uint8, BGR.

    Raises
    ------
    InputError
        For an unknown camera or a frame not in the reconstruction (a ``ValueError``).

    Example
    -------
    >>> from skeletrack.synthetic import make_scene
    >>> from skeletrack.pipeline import reconstruct
    >>> scene = make_scene("demo", seed=0)
    >>> rec = reconstruct(scene.detections)
    >>> render_frame(rec, scene.rig, 0, "cam_01").shape
    (1080, 1920, 3)
    """
    frame = _check_frame(rec, frame)
    return _render(rec, cam=_check_camera(rig, camera), skeletons=rec.frame_points(frame), image=image, width=width)


def _render(rec: Reconstruction, cam: Camera, skeletons: tuple[np.ndarray, np.ndarray], image, width,
            label: str | None = None):
    """:func:`render_frame` of checked arguments and the frame's ``skeletons`` (ids (K,), points
    (K, J, 3)); ``label`` names the picture in its top-left corner."""
    img = None if image is None else _check_image(image, f"image of camera {cam.name!r}")
    size = _camera_size(cam, img)
    out_w, out_h = _output_size(size, width)
    if img is None:
        canvas = np.empty((out_h, out_w, 3), np.uint8)
        canvas[:] = BACKGROUND_BGR
    elif img.shape[1] != out_w or img.shape[0] != out_h:
        interp = cv2.INTER_AREA if img.shape[1] > out_w else cv2.INTER_LINEAR
        canvas = cv2.resize(img, (out_w, out_h), interpolation=interp)
    else:
        canvas = img.copy()
    ids, points = skeletons
    if len(ids):
        uv = _project(cam, points, size)
        # Pixel centres are at integer coordinates: scale about the corner, not the first centre.
        uv = (uv + 0.5) * np.array([out_w / size[0], out_h / size[1]]) - 0.5
        _draw_skeletons(canvas, rec.skeleton, ids, uv, _band(out_w, label)[-1] if label else None)
    if label:
        _label_tile(canvas, label)
    return canvas


def _band(width: int, text: str):
    """Font scale, thickness, padding and box (x0, y0, x1, y1) of a tile's name band."""
    scale = max(0.5, width / 1000.0)
    thickness = max(1, int(round(scale * 1.6)))
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    pad = max(4, int(round(6 * scale)))
    return scale, thickness, pad, th, (0, 0, tw + 2 * pad, th + base + 2 * pad)


def _label_tile(tile: np.ndarray, text: str) -> None:
    """Write ``text`` on a dark band in the top-left corner."""
    scale, thickness, pad, th, (_, _, x1, y1) = _band(tile.shape[1], text)
    band = tile[:y1, :x1]
    band[:] = (0.35 * band + 0.65 * np.array(_LABEL_BAND_BGR)).astype(np.uint8)
    cv2.putText(tile, text, (pad, pad + th), cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), thickness, cv2.LINE_AA)


def render_grid(rec: Reconstruction, rig: Rig, frame: int, images: Mapping[str, np.ndarray | None] | None = None,
                *, width: int = 640, columns: int | None = None) -> np.ndarray:
    """Every camera of the rig at one frame, side by side, each labelled with its name.

    Parameters
    ----------
    rec : Reconstruction
    rig : Rig
    frame : int
        A frame number of ``rec.frames``.
    images : mapping of camera name to (H, W, 3) uint8 BGR or None, optional
        Backgrounds; cameras absent or None get a blank picture.
    width : int
        Width of each camera's tile in pixels (heights in proportion).
    columns : int, optional
        Tiles per row; default ``ceil(sqrt(C))``.

    Returns
    -------
    (H, W, 3) uint8, BGR: rows of tiles, padded with black where heights differ.

    Raises
    ------
    InputError
        For a frame not in the reconstruction, or an image for a camera the rig does not have.
    """
    frame = _check_frame(rec, frame)
    images = dict(images or {})
    unknown = sorted(set(images) - set(rig.names))
    if unknown:
        raise InputError(f"images given for cameras not in the calibration: {unknown}; cameras: {', '.join(rig.names)}")
    columns = int(columns) if columns else int(math.ceil(math.sqrt(len(rig))))
    if columns <= 0:
        raise ValueError(f"columns must be positive; got {columns}")
    return _grid(rec, rig, frame, rec.frame_points(frame), images, width, columns)


def _grid(rec: Reconstruction, rig: Rig, frame: int, skeletons, images: Mapping, width: int, columns: int):
    """:func:`render_grid` of checked arguments and the frame's ``skeletons``."""
    n = len(rig)
    tiles = []
    for cam in rig:
        name = f"camera {cam.name}" if cam.name.isdigit() else cam.name
        tile = _render(rec, cam, skeletons, images.get(cam.name), width, label=f"{name}   frame {frame}")
        cv2.rectangle(tile, (0, 0), (tile.shape[1] - 1, tile.shape[0] - 1), (0, 0, 0), 1)
        tiles.append(tile)
    rows = []
    for r in range(0, n, columns):
        row = tiles[r:r + columns]
        h = max(t.shape[0] for t in row)
        row = [np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in row]
        row += [np.zeros((h, width, 3), np.uint8)] * (columns - len(row))
        rows.append(np.concatenate(row, axis=1))
    return np.concatenate(rows, axis=0)
