"""Helpers shared by the readers and writers: checked text and JSON loading, numeric checks,
atomic writes.

Every reader turns a bad file into one :class:`~skeletrack.errors.InputError` that names the
file and says what is wrong; these helpers do the common part.
"""

from __future__ import annotations

import functools
import json
import os
import re
import tempfile
from pathlib import Path
from contextlib import contextmanager
from typing import IO, Any, Iterator

import numpy as np

from ..errors import InputError
from ..skeleton import Skeleton, get_skeleton

__all__ = [
    "read_bytes",
    "read_text",
    "load_json",
    "numeric_array",
    "frame_number",
    "atomic_write_text",
    "short_repr",
]


def read_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of a file; InputError when it is missing, a folder or unreadable."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except IsADirectoryError:
        raise InputError("expected a file; got a folder", path) from None
    except OSError as e:
        raise InputError(f"cannot read the file ({e.strerror or e})", path) from None


def read_text(path: str | os.PathLike, *, allow_empty: bool = False) -> str:
    """A file's UTF-8 text (a leading byte-order mark is dropped).

    Raises
    ------
    InputError
        Missing or unreadable file, non-UTF-8 bytes, or an empty file (unless ``allow_empty``).
    """
    data = read_bytes(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(
            f"is not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})", path
        ) from None
    if not allow_empty and not text.strip():
        raise InputError("the file is empty", path)
    return text


def load_json(path: str | os.PathLike, text: str | None = None) -> Any:
    """Parse a JSON file, turning every failure into an InputError naming the file.

    Parameters
    ----------
    path : path-like
        The file (read unless ``text`` is given; always used in messages).
    text : str, optional
        The file's content, when already read.
    """
    if text is None:
        text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        what = "truncated JSON" if e.pos >= len(text.rstrip()) else "invalid JSON"
        raise InputError(f"{what} at line {e.lineno}, column {e.colno}: {e.msg}", path) from None
    except RecursionError:
        raise InputError("invalid JSON: nested too deeply", path) from None


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr`` cut to ``limit`` characters, for error messages."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_number(v: Any) -> bool:
    return (isinstance(v, (int, float, np.integer, np.floating))) and not isinstance(v, (bool, np.bool_))


def _check_numbers(value: Any) -> Any:
    """The first non-numeric leaf of a nested list, or ``None`` when all are numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf":
            return None
        if value.dtype.kind == "O":
            for v in value.flat:
                bad = _check_numbers(v)
                if bad is not None:
                    return bad
            return None
        return _Bad(value.flat[0]) if value.size else None
    if isinstance(value, (list, tuple)):
        for v in value:
            bad = _check_numbers(v)
            if bad is not None:
                return bad
        return None
    if _is_number(value):
        return None
    # A sentinel object distinct from None, so that a JSON null is reported too.
    return _Bad(value)


class _Bad:
    def __init__(self, value: Any):
        self.value = value

    def __repr__(self) -> str:
        return short_repr(self.value)


def _vector_like(shape: tuple[int, ...]) -> bool:
    return sum(1 for n in shape if n != 1) <= 1


def numeric_array(
    value: Any,
    what: str,
    path: str | os.PathLike | None,
    shape: tuple[int, ...] | None = None,
    *,
    finite: bool = True,
) -> np.ndarray:
    """Check a value read from a file and return it as a float64 array.

    Parameters
    ----------
    value : nested lists of numbers, or an ndarray
    what : str
        What the value is, for messages (``"camera '0': 'K'"``).
    path : path-like or None
        The file it came from.
    shape : tuple of int, optional
        Expected shape. Vectors are reshaped freely (a 3x1, 1x3 or flat list of 3 numbers all fit
        ``(3,)`` or ``(3, 1)``); matrices must match exactly.
    finite : bool
        Reject NaN and infinite values.

    Returns
    -------
    ndarray, float64, of ``shape`` when given.

    Raises
    ------
    InputError
        Non-numeric values (strings, null, booleans), ragged lists, integers too large for a float,
        a wrong shape, or non-finite values.
    """
    bad = _check_numbers(value)
    if bad is not None:
        raise InputError(f"{what} must hold numbers; found {bad!r}", path)
    try:
        arr = np.array(value, dtype=float)
    except OverflowError:
        # An integer literal beyond float range (JSON and TOML integers are unbounded).
        raise InputError(f"{what} holds a number too large for a float: {short_repr(value)}", path) from None
    except (ValueError, TypeError):
        raise InputError(f"{what} must be a rectangular array of numbers; got {short_repr(value)}", path) from None
    if shape is not None and arr.shape != tuple(shape):
        if _vector_like(arr.shape) and _vector_like(shape) and arr.size == int(np.prod(shape)):
            arr = arr.reshape(shape)
        else:
            want = (
                "x".join(map(str, shape)) if len(shape) > 1
                else f"{shape[0]} values" if shape else "a single number"
            )
            got = "x".join(map(str, arr.shape)) if arr.ndim > 1 else f"{arr.size} values"
            raise InputError(f"{what} must be {want}; got {got}", path)
    if finite and not np.all(np.isfinite(arr)):
        raise InputError(f"{what} contains NaN or infinite values: {short_repr(arr.tolist())}", path)
    return arr


_DIGITS = re.compile(r"\d+")


def frame_number(stem: str) -> int | None:
    """The last group of digits in a file stem (``"cam01.0012"`` -> 12), or None."""
    groups = _DIGITS.findall(stem)
    return int(groups[-1]) if groups else None


@functools.cache
def _umask() -> int:
    # os.umask can only be read by setting it; done once, at the first write.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def replace_file(tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Move the finished temporary file ``tmp`` onto ``path``: an overwritten file keeps its
    permissions, a new one gets those of the umask (``mkstemp`` gives 0600)."""
    path = Path(path)
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask()
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def discard_file(tmp: str | os.PathLike) -> None:
    """Remove a temporary file, if it is still there."""
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[str]:
    """The name of a new temporary file beside ``path``, moved onto it when the block ends.

    For writers that take a file name (matplotlib, ezc3d, Rerun). An interrupted write leaves
    either the old file or none, never a partial one (the temporary file is removed, also on
    KeyboardInterrupt). The parent folder is created when missing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        replace_file(tmp, path)
    except BaseException:
        discard_file(tmp)
        raise


@contextmanager
def atomic_file(path: str | os.PathLike, *, binary: bool = False) -> Iterator[IO]:
    """An open temporary file beside ``path`` (UTF-8 text, ``\\n`` newlines, unless ``binary``),
    synced and moved onto ``path`` when the block ends (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        kwargs = {} if binary else {"encoding": "utf-8", "newline": "\n"}
        with open(tmp, "wb" if binary else "w", **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically (:func:`atomic_file`).

    Returns
    -------
    Path
        The written file.
    """
    with atomic_file(path) as f:
        f.write(text)
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write a binary file atomically (:func:`atomic_file`).

    Returns
    -------
    Path
        The written file.
    """
    with atomic_file(path, binary=True) as f:
        f.write(data)
    return Path(path)


def named_skeleton(skeleton: "Skeleton | str", path: Path) -> Skeleton:
    """The layout of that name; an unknown name is an :class:`InputError` naming ``path``."""
    try:
        return get_skeleton(skeleton)
    except ValueError as e:
        raise InputError(str(e), path) from None


def resolve_skeleton(skeleton: "Skeleton | str | None", path: Path, guess) -> Skeleton:
    """The layout asked for (:func:`named_skeleton`), or ``guess()`` when none was."""
    return guess() if skeleton is None else named_skeleton(skeleton, path)
