"""Errors raised for bad user input.

Every reader raises :class:`InputError` with the offending file and one sentence saying what is
wrong, so that the command line can print one line and exit 2 instead of a traceback.
"""

from __future__ import annotations

import os

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input: a malformed file, an inconsistent calibration, mismatched names...

    Parameters
    ----------
    message : str
        What is wrong, as one sentence (``"expected 25 keypoints per person, got 18"``).
    path : str or os.PathLike, optional
        The file or folder at fault; prefixed to the message.
    """

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)
