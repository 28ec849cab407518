"""Camera calibration readers (six layouts) and a Pose2Sim TOML writer.

Every reader returns a :class:`~skeletrack.camera.Rig` in skeletrack's convention: metres,
camera-from-world ``x_cam = R @ x_world + t``, OpenCV distortion order. Layouts:

``toml``
    Pose2Sim / anipose: one ``[cam_xx]`` table per camera with ``name``, ``size`` [W, H],
    ``matrix`` (3x3), ``distortions`` (4, 5 or 8 values), ``rotation`` (Rodrigues vector),
    ``translation`` (metres), ``fisheye``, optional ``time_offset_frames`` (float, frames; see
    :class:`~skeletrack.camera.Camera`). Tables with none of these keys (``[metadata]``) are
    skipped; a table with some is a camera, and lacking ``matrix``, ``rotation`` or
    ``translation`` is an error naming it.
``opencv``
    EasyMocap ``intri.yml`` + ``extri.yml`` (``cv2.FileStorage``): ``names``, ``K_<n>``,
    ``dist_<n>``, ``R_<n>`` (Rodrigues) or ``Rot_<n>`` (3x3), ``T_<n>`` (metres), optional
    ``H_<n>``/``W_<n>``.
``pmat``
    Plain 3x4 projection matrices (Shelf/Campus ``P0.txt``...), one per file.
``4da``
    4D Association ``calibration.json``: per camera ``K`` (9 values), ``RT`` (3x4, metres),
    ``imgSize``.
``voxelpose``
    VoxelPose JSON: per camera ``R``, ``T`` (the camera centre, millimetres), ``fx, fy, cx, cy``,
    ``k`` (k1, k2, k3), ``p`` (p1, p2).
``panoptic``
    CMU Panoptic ``calibration_<session>.json``: ``cameras`` list with ``name``, ``resolution``,
    ``K``, ``distCoef``, ``R``, ``t`` (centimetres).
"""

from __future__ import annotations

import logging
import math
import os
import re
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..camera import Camera, Rig, check_rotation, rotation_from_vector
from ..errors import InputError
from ._util import atomic_write_text, load_json, numeric_array, read_text, short_repr

__all__ = ["CALIBRATION_FORMATS", "read_calibration", "write_calibration_toml"]

logger = logging.getLogger(__name__)

if TYPE_CHECKING:  # OpenCV is imported by the readers and writers that use it (0.06 s)
    import cv2

CALIBRATION_FORMATS: tuple[str, ...] = ("toml", "opencv", "pmat", "4da", "voxelpose", "panoptic")

_FORMAT_ALIASES = {
    "pose2sim": "toml", "anipose": "toml", "easymocap": "opencv", "yml": "opencv", "yaml": "opencv",
    "projection": "pmat", "p": "pmat", "shelf": "pmat", "campus": "pmat", "4d_association": "4da",
    "4dassociation": "4da", "cmu": "panoptic",
}
_JSON_FORMATS = ("4da", "voxelpose", "panoptic")
_DIST_KEYS_4DA = ("distCoeff", "distCoeffs", "distCoef", "dist", "distortion", "D")


# ----- small checked accessors ---------------------------------------------------------------

def _camera(path: Path, name: str, K, R, t, dist=(), size=(0, 0), fisheye=False,
            time_offset_frames=0.0) -> Camera:
    """A Camera, its validation errors re-raised as InputError naming the file."""
    try:
        return Camera(name, K, R, t, dist, size, fisheye, time_offset_frames)
    except ValueError as e:
        raise InputError(str(e), path) from None


def _key(d: dict, key: str, cam: str, path: Path) -> Any:
    if key not in d:
        raise InputError(f"camera {cam!r} has no {key!r} key (keys: {sorted(d)})", path)
    return d[key]


def _matrix(value: Any, what: str, path: Path, rows: int, cols: int) -> np.ndarray:
    """A rows x cols matrix given nested or flat (row-major)."""
    arr = numeric_array(value, what, path)
    if arr.shape == (rows * cols,):
        arr = arr.reshape(rows, cols)
    if arr.shape != (rows, cols):
        raise InputError(f"{what} must be {rows}x{cols} ({rows * cols} numbers); got shape {arr.shape}", path)
    return arr


def _vector(value: Any, what: str, path: Path, sizes: tuple[int, ...]) -> np.ndarray:
    """A vector of one of the allowed lengths, given flat, as a row or as a column."""
    arr = numeric_array(value, what, path)
    if sum(1 for n in arr.shape if n != 1) > 1 or arr.size not in sizes:
        allowed = " or ".join(map(str, sizes))
        raise InputError(f"{what} must be {allowed} numbers; got shape {arr.shape}", path)
    return arr.reshape(-1)


def _size(value: Any, what: str, path: Path) -> tuple[int, int]:
    wh = _vector(value, what, path, (2,))
    if np.any(wh < 0) or np.any(wh != np.round(wh)):
        raise InputError(f"{what} must be two non-negative whole numbers [width, height]; got {wh.tolist()}", path)
    return int(wh[0]), int(wh[1])


def _rotation(value: Any, what: str, path: Path) -> np.ndarray:
    """A rotation given as a Rodrigues vector (3 values) or a 3x3 matrix."""
    arr = numeric_array(value, what, path)
    if arr.size == 3 and sum(1 for n in arr.shape if n != 1) <= 1:
        return rotation_from_vector(arr)
    if arr.shape == (3, 3):
        return arr
    raise InputError(f"{what} must be a Rodrigues vector (3 numbers) or a 3x3 matrix; got shape {arr.shape}", path)


def _scalar(value: Any, what: str, path: Path) -> float:
    return float(numeric_array(value, what, path, shape=()))


# ----- format recognition ------------------------------------------------------------------

def _canonical_format(format: str | None, path: Path) -> str | None:
    if format is None:
        return None
    key = str(format).strip().lower().replace("-", "_")
    key = _FORMAT_ALIASES.get(key, key)
    if key not in CALIBRATION_FORMATS:
        raise InputError(f"unknown calibration format {format!r}; known: {', '.join(CALIBRATION_FORMATS)}", path)
    return key


def _opencv_pair(folder: Path) -> tuple[Path, Path] | None:
    for ext in (".yml", ".yaml"):
        intri, extri = folder / f"intri{ext}", folder / f"extri{ext}"
        if intri.is_file() and extri.is_file():
            return intri, extri
    return None


_P_FILE = re.compile(r"^P(\d*)$", re.IGNORECASE)


def _p_files(folder: Path) -> list[Path]:
    """``P*.txt`` files of a folder, sorted by their number."""
    files = [f for f in folder.iterdir() if f.is_file() and f.suffix.lower() == ".txt" and f.stem[:1] in "Pp"]
    numbered = [f for f in files if (m := _P_FILE.match(f.stem)) and m.group(1)]
    files = numbered or files  # P0.txt, P1.txt... when there are any; other P*.txt files only if not

    def order(f: Path):
        m = _P_FILE.match(f.stem)
        return (0, int(m.group(1)), f.stem) if m and m.group(1) else (1, 0, f.stem)

    return sorted(files, key=order)


_TOML_TABLE = re.compile(r"^\s*\[[^\[\]]+\]\s*(#.*)?$", re.MULTILINE)
_NUMBER_LINE = re.compile(r"^\s*[-+0-9.eE]+([\s,]+[-+0-9.eE]+)*[\s,]*$")


def _json_layout(data: Any, path: Path) -> str:
    """Which JSON calibration layout ``data`` is."""
    if isinstance(data, dict) and isinstance(data.get("cameras"), list):
        return "panoptic"
    if isinstance(data, dict) and data:
        name, first = next(iter(data.items()))
        if not isinstance(first, dict):
            raise InputError(
                "JSON calibration of unknown layout: expected an object of per-camera objects "
                f"(4D Association, VoxelPose) or a 'cameras' list (CMU Panoptic); camera {name!r} is "
                f"{short_repr(first)}",
                path,
            )
        # The first camera that shows its layout: one lacking a key then gets the reader's message.
        for cam in data.values():
            if isinstance(cam, dict) and "RT" in cam:
                return "4da"
            if isinstance(cam, dict) and {"R", "T"} <= set(cam) and ("fx" in cam or "K" not in cam):
                return "voxelpose"
        raise InputError(
            "JSON calibration of unknown layout: expected per-camera objects with 'K' and 'RT' "
            "(4D Association) or 'R', 'T', 'fx', 'fy', 'cx', 'cy' (VoxelPose), or a 'cameras' "
            f"list (CMU Panoptic); the first camera has keys {sorted(first)}",
            path,
        )
    if isinstance(data, dict) and not data:
        raise InputError("the calibration holds no camera (empty JSON object)", path)
    raise InputError(
        "JSON calibration of unknown layout: expected an object of per-camera objects "
        f"(4D Association, VoxelPose) or a 'cameras' list (CMU Panoptic); got {type(data).__name__}",
        path,
    )


def _sniff_file(path: Path) -> tuple[str, Any]:
    """(format, parsed content or text) of a calibration file, recognised from its content."""
    name = path.name.lower()
    if re.match(r"^(intri|extri).*\.ya?ml$", name):
        return "opencv", None
    text = read_text(path)
    head = text.lstrip()
    if head.startswith("%YAML"):
        return "opencv", None
    if head.startswith("{") or path.suffix.lower() == ".json":
        data = load_json(path, text)
        return _json_layout(data, path), data
    if path.suffix.lower() == ".toml" or _TOML_TABLE.search(text):
        return "toml", text
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if lines and all(_NUMBER_LINE.match(ln) for ln in lines):
        return "pmat", text
    raise InputError(
        f"cannot recognise the calibration format from the content; known formats: "
        f"{', '.join(CALIBRATION_FORMATS)} (pass format= to force one)",
        path,
    )


def _resolve(path: Path, fmt: str | None) -> tuple[str, Path, Any]:
    """(format, file or folder to read, pre-parsed content or None)."""
    if not path.exists():
        raise InputError("calibration not found", path)
    if path.is_dir():
        if fmt in (None, "opencv") and _opencv_pair(path):
            return "opencv", path, None
        if fmt in (None, "pmat") and _p_files(path):
            return "pmat", path, None
        if fmt in ("opencv", "pmat"):
            want = "intri.yml and extri.yml" if fmt == "opencv" else "P*.txt files"
            raise InputError(f"the folder has no {want}", path)
        exts = {".toml"} if fmt == "toml" else {".json"} if fmt in _JSON_FORMATS else {".toml", ".json"}
        found = sorted(f for f in path.iterdir() if f.is_file() and f.suffix.lower() in exts)
        if len(found) != 1:
            what = "no calibration file" if not found else f"several candidate files {[f.name for f in found]}"
            raise InputError(
                f"{what} in the folder: expected intri.yml + extri.yml, P*.txt files, or one "
                ".toml or .json calibration; pass the file itself",
                path,
            )
        path = found[0]
    if fmt is None:
        fmt, content = _sniff_file(path)
        return fmt, path, content
    if fmt in _JSON_FORMATS:
        return fmt, path, load_json(path)
    return fmt, path, None


# ----- readers -------------------------------------------------------------------------------

#: The keys of a Pose2Sim / anipose camera table (``matrix``, ``rotation`` and ``translation`` required).
_TOML_CAMERA_KEYS = frozenset({"name", "size", "matrix", "distortions", "rotation", "translation", "fisheye"})


def _read_toml(path: Path, text: str | None) -> list[Camera]:
    text = read_text(path) if text is None else text
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"invalid TOML: {e}", path) from None
    cameras = []
    for section, table in data.items():
        # A table with any camera key is a camera, and must have them all: dropping it would
        # leave its detections matching no camera. [metadata] has none.
        if not isinstance(table, dict) or not _TOML_CAMERA_KEYS & set(table):
            continue
        name = str(table.get("name", section))
        where = f"camera {name!r}"
        K = _matrix(_key(table, "matrix", name, path), f"{where}: 'matrix'", path, 3, 3)
        R = _rotation(_key(table, "rotation", name, path), f"{where}: 'rotation'", path)
        t = _vector(_key(table, "translation", name, path), f"{where}: 'translation'", path, (3,))
        dist = _vector(table.get("distortions", []), f"{where}: 'distortions'", path, (0, 4, 5, 8))
        size = _size(table["size"], f"{where}: 'size'", path) if "size" in table else (0, 0)
        fisheye = table.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise InputError(f"{where}: 'fisheye' must be true or false; got {short_repr(fisheye)}", path)
        offset = _time_offset(table, where, path)
        cameras.append(_camera(path, name, K, R, t, dist, size, fisheye, offset))
    if not cameras:
        raise InputError(f"the calibration holds no camera (no table with a camera key: "
                         f"{', '.join(sorted(_TOML_CAMERA_KEYS))})", path)
    return cameras


def _time_offset(table: dict, where: str, path: Path) -> float:
    """The optional ``time_offset_frames`` of a TOML camera table (0 when absent)."""
    value = table.get("time_offset_frames", 0.0)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: 'time_offset_frames' must be a finite number of frames; got "
                         f"{short_repr(value)}", path)
    return float(value)


def _fs_open(path: Path) -> cv2.FileStorage:
    import cv2

    read_text(path)  # missing file, non-UTF-8 and empty file get their own messages
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:
        # OpenCV raises SystemError wrapping cv2.error for parse failures.
        cause = e.__cause__ if isinstance(e, SystemError) and e.__cause__ else e
        text = " ".join(str(cause).split())
        m = re.search(r"\((\d+)\): (.+?)'?$", text)  # OpenCV ends with "<file>(<line>): <what>'"
        msg = f"at line {m.group(1)}: {m.group(2)}" if m else (text or type(cause).__name__)
        raise InputError(f"invalid OpenCV YAML {msg}", path) from None
    if not fs.isOpened():
        raise InputError("cannot open as an OpenCV FileStorage file", path)
    return fs


def _fs_matrix(fs: cv2.FileStorage, key: str, path: Path, required: bool = True,
               camera: str | None = None) -> np.ndarray | None:
    import cv2

    node = fs.getNode(key)
    if node.isNone():
        if required:
            raise InputError(f"camera {camera!r} has no {key!r} key" if camera is not None else f"missing key {key!r}",
                             path)
        return None
    if node.isSeq():
        values = []
        for i in range(node.size()):
            item = node.at(i)
            if not (item.isReal() or item.isInt()):
                raise InputError(f"{key!r} must hold numbers; item {i} is not a number", path)
            values.append(item.real())
        return numeric_array(values, repr(key), path)
    if node.isReal() or node.isInt():
        return numeric_array([node.real()], repr(key), path)
    if not node.isMap():
        raise InputError(f"{key!r} must be an !!opencv-matrix", path)
    try:
        mat = node.mat()
    except (cv2.error, SystemError):
        raise InputError(f"{key!r} is not a valid !!opencv-matrix (check rows, cols and data)", path) from None
    if mat is None:
        raise InputError(f"{key!r} is not a valid !!opencv-matrix", path)
    return numeric_array(mat, repr(key), path)


def _fs_names(fs: cv2.FileStorage, path: Path) -> list[str] | None:
    node = fs.getNode("names")
    if node.isNone():
        return None
    if not node.isSeq():
        raise InputError("'names' must be a list of camera names", path)
    names = []
    for i in range(node.size()):
        item = node.at(i)
        if item.isString():
            names.append(item.string())
        elif item.isInt():
            names.append(str(int(item.real())))
        else:
            raise InputError(f"'names' item {i} is not a camera name", path)
    return names


_INTRI_PREFIXES = ("K_", "dist_", "H_", "W_")
_EXTRI_PREFIXES = ("Rot_", "R_", "T_")


def _check_opencv_names(fs: cv2.FileStorage, path: Path, names: list[str], prefixes: tuple[str, ...]) -> None:
    """A camera's keys (``K_<n>``...) for a camera missing from ``names`` are an error: it would be dropped."""
    listed = set(names)
    for key in fs.root().keys():
        prefix = next((p for p in prefixes if key.startswith(p)), None)
        if prefix is not None and key[len(prefix):] not in listed:
            raise InputError(f"camera {key[len(prefix):]!r} has a {key!r} key but is not in 'names' {names}", path)


def _read_opencv(path: Path, _content: Any = None) -> list[Camera]:
    if path.is_dir():
        pair = _opencv_pair(path)
        if pair is None:
            raise InputError("the folder has no intri.yml and extri.yml", path)
        intri, extri = pair
    else:
        name = path.name
        low = name.lower()
        if low.startswith("intri"):
            intri, extri = path, path.with_name("extri" + name[5:])
        elif low.startswith("extri"):
            intri, extri = path.with_name("intri" + name[5:]), path
        else:
            raise InputError("an OpenCV calibration is a pair intri.yml + extri.yml; pass their folder", path)
        for f in (intri, extri):
            if not f.is_file():
                raise InputError(f"missing {f.name} next to {path.name}", f)
    fi, fe = _fs_open(intri), _fs_open(extri)
    names = _fs_names(fi, intri)
    if names is None:
        names = _fs_names(fe, extri)
    if names is None:
        raise InputError("missing key 'names' (the list of camera names)", intri)
    _check_opencv_names(fi, intri, names, _INTRI_PREFIXES)
    _check_opencv_names(fe, extri, names, _EXTRI_PREFIXES)
    cameras = []
    for name in names:
        K = _matrix(_fs_matrix(fi, f"K_{name}", intri, camera=name), f"'K_{name}'", intri, 3, 3)
        dist = _fs_matrix(fi, f"dist_{name}", intri, required=False)
        dist = np.zeros(0) if dist is None else _vector(dist, f"'dist_{name}'", intri, (0, 4, 5, 8))
        rot = _fs_matrix(fe, f"Rot_{name}", extri, required=False)
        if rot is None:
            rot = _fs_matrix(fe, f"R_{name}", extri, required=False)
        if rot is None:
            raise InputError(f"camera {name!r} has no 'R_{name}' or 'Rot_{name}' key", extri)
        R = _rotation(rot, f"rotation of camera {name!r}", extri)
        try:  # checked here so that the message names extri.yml, where R comes from
            R = check_rotation(R, f"camera {name!r}: R")
        except ValueError as e:
            raise InputError(str(e), extri) from None
        t = _vector(_fs_matrix(fe, f"T_{name}", extri, camera=name), f"'T_{name}'", extri, (3,))
        h = _fs_matrix(fi, f"H_{name}", intri, required=False)
        w = _fs_matrix(fi, f"W_{name}", intri, required=False)
        size = (0, 0)
        if h is not None and w is not None:
            size = _size(np.concatenate([w.reshape(-1), h.reshape(-1)]), f"'W_{name}', 'H_{name}'", intri)
        cameras.append(_camera(intri, name, K, R, t, dist, size))
    fi.release()
    fe.release()
    if not cameras:
        raise InputError("the calibration holds no camera ('names' is empty)", intri)
    return cameras


def _pmat_name(path: Path) -> str:
    m = _P_FILE.match(path.stem)
    return m.group(1) if m and m.group(1) else path.stem


def _read_pmat_file(path: Path, text: str | None = None) -> Camera:
    text = read_text(path) if text is None else text
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        tokens = [tok for tok in re.split(r"[\s,;]+", line.strip()) if tok]
        if not tokens:
            continue
        try:
            rows.append([float(tok) for tok in tokens])
        except ValueError:
            bad = next(tok for tok in tokens if not _is_float(tok))
            raise InputError(f"line {lineno}: {bad!r} is not a number", path) from None
    if len(rows) != 3 or any(len(r) != 4 for r in rows):
        raise InputError(
            f"expected a 3x4 projection matrix (3 lines of 4 numbers); got {len(rows)} lines of "
            f"{[len(r) for r in rows]} numbers",
            path,
        )
    P = numeric_array(rows, "projection matrix", path, shape=(3, 4))
    try:
        return Camera.from_projection(_pmat_name(path), P)
    except ValueError as e:
        raise InputError(str(e), path) from None


def _is_float(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _read_pmat(path: Path, text: str | None = None) -> list[Camera]:
    if path.is_dir():
        return [_read_pmat_file(f) for f in _p_files(path)]
    return [_read_pmat_file(path, text)]


def _camera_tables(data: Any, path: Path) -> list[tuple[str, dict]]:
    if not isinstance(data, dict):
        raise InputError(f"expected a JSON object of cameras; got {type(data).__name__}", path)
    out = []
    for name, cam in data.items():
        if not isinstance(cam, dict):
            raise InputError(f"camera {name!r} must be a JSON object; got {short_repr(cam)}", path)
        out.append((str(name), cam))
    return out


def _read_4da(path: Path, data: Any) -> list[Camera]:
    cameras = []
    for name, cam in _camera_tables(data, path):
        where = f"camera {name!r}"
        K = _matrix(_key(cam, "K", name, path), f"{where}: 'K'", path, 3, 3)
        RT = _matrix(_key(cam, "RT", name, path), f"{where}: 'RT'", path, 3, 4)
        size = _size(cam["imgSize"], f"{where}: 'imgSize'", path) if "imgSize" in cam else (0, 0)
        dist_key = next((k for k in _DIST_KEYS_4DA if k in cam), None)
        dist = np.zeros(0)
        if dist_key is not None:
            dist = _vector(cam[dist_key], f"{where}: {dist_key!r}", path, (0, 4, 5, 8))
        cameras.append(_camera(path, name, K, RT[:, :3], RT[:, 3], dist, size))
    return cameras


def _read_voxelpose(path: Path, data: Any) -> list[Camera]:
    cameras = []
    for name, cam in _camera_tables(data, path):
        where = f"camera {name!r}"
        R = _matrix(_key(cam, "R", name, path), f"{where}: 'R'", path, 3, 3)
        centre_mm = _vector(_key(cam, "T", name, path), f"{where}: 'T'", path, (3,))
        f = [_scalar(_key(cam, k, name, path), f"{where}: {k!r}", path) for k in ("fx", "fy", "cx", "cy")]
        k = _vector(cam.get("k", [0, 0, 0]), f"{where}: 'k'", path, (3,))
        p = _vector(cam.get("p", [0, 0]), f"{where}: 'p'", path, (2,))
        K = np.array([[f[0], 0.0, f[2]], [0.0, f[1], f[3]], [0.0, 0.0, 1.0]])
        # x_cam = R (X_mm - T) / 1000 = R X_m - R T / 1000.
        t = -R @ (centre_mm / 1000.0)
        dist = np.array([k[0], k[1], p[0], p[1], k[2]])
        cameras.append(_camera(path, name, K, R, t, dist))
    return cameras


def _read_panoptic(path: Path, data: Any) -> list[Camera]:
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), list):
        raise InputError("expected a CMU Panoptic calibration: an object with a 'cameras' list", path)
    cameras = []
    for i, cam in enumerate(data["cameras"]):
        if not isinstance(cam, dict):
            raise InputError(f"cameras[{i}] must be a JSON object; got {short_repr(cam)}", path)
        label = str(cam.get("name", f"cameras[{i}]"))
        name = str(_key(cam, "name", label, path))
        where = f"camera {name!r}"
        K = _matrix(_key(cam, "K", name, path), f"{where}: 'K'", path, 3, 3)
        R = _matrix(_key(cam, "R", name, path), f"{where}: 'R'", path, 3, 3)
        t_cm = _vector(_key(cam, "t", name, path), f"{where}: 't'", path, (3,))
        dist = _vector(cam.get("distCoef", []), f"{where}: 'distCoef'", path, (0, 4, 5, 8))
        size = _size(cam["resolution"], f"{where}: 'resolution'", path) if "resolution" in cam else (0, 0)
        cameras.append(_camera(path, name, K, R, t_cm / 100.0, dist, size))
    return cameras


_READERS: dict[str, Callable[[Path, Any], list[Camera]]] = {
    "toml": _read_toml,
    "opencv": _read_opencv,
    "pmat": _read_pmat,
    "4da": _read_4da,
    "voxelpose": _read_voxelpose,
    "panoptic": _read_panoptic,
}


def read_calibration(path: str | os.PathLike, format: str | None = None) -> Rig:
    """Read a multi-camera calibration.

    Parameters
    ----------
    path : path-like
        A calibration file, or a folder holding ``intri.yml`` + ``extri.yml``, ``P*.txt`` files,
        or a single ``.toml`` / ``.json`` calibration.
    format : str, optional
        One of :data:`CALIBRATION_FORMATS` (``"toml"``, ``"opencv"``, ``"pmat"``, ``"4da"``,
        ``"voxelpose"``, ``"panoptic"``); recognised from the content when omitted.

    Returns
    -------
    Rig
        Cameras in file order, metres, ``x_cam = R @ x_world + t``. Image sizes are ``(0, 0)``
        where the file does not give them (``pmat``, ``voxelpose``, ``opencv`` without ``H_``/``W_``).

    Raises
    ------
    InputError
        Missing or unreadable file, malformed content, a missing key, non-numeric or non-finite
        values, wrong shapes, a singular ``K``, a non-rotation ``R``, duplicate camera names, an
        empty calibration, or an unknown format. The message names the file.

    Example
    -------
    >>> rig = read_calibration("shelf/4da/calibration.json")  # doctest: +SKIP
    >>> rig.names  # doctest: +SKIP
    ('0', '1', '2', '3', '4')
    """
    path = Path(path)
    fmt = _canonical_format(format, path)
    fmt, target, content = _resolve(path, fmt)
    cameras = _READERS[fmt](target, content)
    if not cameras:
        raise InputError("the calibration holds no camera", target)
    try:
        rig = Rig(cameras)
    except ValueError as e:
        raise InputError(str(e), target) from None
    logger.debug("read %d cameras (%s) from %s", len(rig), fmt, target)
    return rig


# ----- writer --------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_float(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write a non-finite value {x} to a calibration")
    return repr(x)


def _toml_list(values) -> str:
    return "[ " + ", ".join(_toml_float(v) for v in values) + "]"


def _pose2sim_distortions(cam: Camera) -> np.ndarray:
    """Distortion coefficients to write: Pose2Sim's 4 (k1, k2, p1, p2) unless more are non-zero."""
    d = np.zeros(4) if cam.dist.size == 0 else cam.dist
    if cam.fisheye:
        return d
    if d.size == 8 and not np.any(d[5:]):
        d = d[:5]
    if d.size == 5 and d[4] == 0:
        d = d[:4]
    return d


def write_calibration_toml(rig: Rig, path: str | os.PathLike) -> Path:
    """Write a rig as a Pose2Sim / anipose calibration TOML, atomically.

    Parameters
    ----------
    rig : Rig
    path : path-like
        The ``.toml`` file to write (its folder is created if needed). The file is written to a
        temporary file in the same folder and then renamed over ``path``, so that an interrupted
        write never leaves a partial file.

    Returns
    -------
    Path
        The written file.

    Notes
    -----
    One ``[<camera name>]`` table per camera with ``name``, ``size``, ``matrix``, ``distortions``
    (4 values unless ``k3``... are non-zero), ``rotation`` (Rodrigues vector), ``translation``
    (metres) and ``fisheye``, plus ``time_offset_frames`` when the camera's is not 0 (its frame f
    shows the first camera's frame ``f + time_offset_frames``), then ``[metadata]`` with
    ``adjusted = false`` and ``error = 0.0``.
    Floats are written with ``repr`` so that :func:`read_calibration` gives back the same numbers.

    Example
    -------
    >>> write_calibration_toml(rig, "calibration/Calib_board.toml")  # doctest: +SKIP
    """
    lines = []
    used = {"metadata"}
    for i, cam in enumerate(rig):
        # The table key only has to be unique (the name is in ``name``); [metadata] is reserved.
        key = cam.name
        while key in used:
            key = f"cam_{i:02d}" if key == cam.name else key + "_"
        used.add(key)
        key = key if _BARE_KEY.match(key) else _toml_string(key)
        rvec = _rotation_vector(cam.R)
        lines += [
            f"[{key}]",
            f"name = {_toml_string(cam.name)}",
            f"size = {_toml_list(cam.size)}",
            "matrix = [ " + ", ".join(_toml_list(row) for row in cam.K) + "]",
            f"distortions = {_toml_list(_pose2sim_distortions(cam))}",
            f"rotation = {_toml_list(rvec)}",
            f"translation = {_toml_list(cam.t)}",
            f"fisheye = {'true' if cam.fisheye else 'false'}",
        ]
        if cam.time_offset_frames != 0:
            lines.append(f"time_offset_frames = {_toml_float(cam.time_offset_frames)}")
        lines.append("")
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    out = atomic_write_text(path, "\n".join(lines))
    logger.debug("wrote %d cameras to %s", len(rig), out)
    return out


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """(3,) Rodrigues vector of a rotation (OpenCV's, imported here: only writers need it)."""
    import cv2

    return cv2.Rodrigues(np.ascontiguousarray(R))[0].reshape(3)
