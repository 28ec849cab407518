"""Reading the detections ahead of the per-frame step, in a second process.

Per-frame OpenPose or COCO files cost about 0.1 ms each to open, parse and check: on a small rig
(4 cameras, 2 people) reading is a third of a frame's time, and at the start of a run the frames
wait while numba loads the kernels (0.4 s). A forked child process iterates the sequence and
sends its frames, a few at a time, through a queue; the parent's frames arrive already parsed,
and the first of them during the kernels' loading. The frames are the same (pickled arrays are
bit-exact), in the same order, and an error of the reader (a malformed file) is raised in the
parent as it was raised in the child, when the frame it concerns is reached.

It applies only where it pays and is safe: a sequence read from files on demand
(``DetectionSequence.from_files``), enough frames, two cores or more, Linux (``fork``: the child
inherits the reader without pickling it), and no other Python thread running in the parent (a
fork copies locks as they are). ``SKELETRACK_READ_AHEAD=0`` turns it off.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import sys
import threading
from typing import Iterable, Iterator

from ..structures import FrameDetections

__all__ = ["worth_reading_ahead", "read_ahead"]

#: Frames per message: fewer, larger messages than one per frame (each costs a lock and a pipe write).
BATCH = 16
#: Messages the child may hold unread (memory bound: 64 x 16 frames of a 4-camera rig is ~10 MB).
DEPTH = 64
#: Runs shorter than this read in this process: forking costs a few milliseconds.
MIN_FRAMES = 50


def worth_reading_ahead(detections: object, num_frames: int) -> bool:
    """Should ``detections`` be read in a second process (module docstring)?"""
    if os.environ.get("SKELETRACK_READ_AHEAD", "") == "0":
        return False
    return (bool(getattr(detections, "from_files", False)) and num_frames >= MIN_FRAMES
            and (os.cpu_count() or 1) >= 2 and sys.platform.startswith("linux") and threading.active_count() == 1)


class read_ahead:
    """The frames of ``detections``, in order, read by a forked child process that starts at once.

    An iterator; :meth:`close` (also on garbage collection) stops the child when the consumer stops
    early. Exceptions of the reader are re-raised here as they were raised there, after the frames
    before them; a child that dies without a word (killed) raises RuntimeError.
    """

    def __init__(self, detections: Iterable[FrameDetections]):
        ctx = multiprocessing.get_context("fork")
        self._messages = ctx.Queue(DEPTH)
        self._child = ctx.Process(target=_read, args=(detections, self._messages, os.getpid()),
                                  name="skeletrack-read-ahead", daemon=True)
        self._child.start()
        self._frames: Iterator[FrameDetections] = iter(())
        self._done = False

    def __iter__(self) -> "read_ahead":
        return self

    def __next__(self) -> FrameDetections:
        while True:
            frame = next(self._frames, None)
            if frame is not None:
                return frame
            if self._done:
                raise StopIteration
            kind, payload = self._receive()
            if kind == "frames":
                self._frames = iter(payload)
            elif kind == "error":
                self.close()
                raise payload
            else:
                self.close()
                raise StopIteration

    def _receive(self):
        while True:
            try:
                return self._messages.get(timeout=1.0)
            except queue.Empty:
                if not self._child.is_alive():
                    self.close()
                    raise RuntimeError(f"the process reading the detections ahead ended (exit code "
                                       f"{self._child.exitcode}) before the last frame") from None

    def close(self) -> None:
        """Stop the child (if it still runs) and release the queue; the iteration ends."""
        if self._done:
            return
        self._done = True
        self._frames = iter(())
        if self._child.is_alive():
            self._child.terminate()
        self._child.join()
        self._messages.close()
        self._messages.join_thread()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - at interpreter exit the modules may be gone
            pass


def _read(detections: Iterable[FrameDetections], messages, parent: int) -> None:
    """The child: every frame, BATCH at a time, then ("end", None); or ("error", exception)."""

    def put(item) -> None:
        while True:
            try:
                messages.put(item, timeout=1.0)
                return
            except queue.Full:  # the parent is busy, or gone (killed): then so is this process
                if os.getppid() != parent:
                    os._exit(0)

    batch: list[FrameDetections] = []
    try:
        for frame in detections:
            batch.append(frame)
            if len(batch) == BATCH:
                put(("frames", batch))
                batch = []
    except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
        if batch:  # the frames before the failing one arrive first, as a plain iteration gives them
            put(("frames", batch))
        put(("error", _portable(exc)))
        return
    if batch:
        put(("frames", batch))
    put(("end", None))


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling as itself, else a RuntimeError with its text."""
    import pickle

    try:
        back = pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any failure to pickle: the text goes instead
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return back if str(back) == str(exc) else RuntimeError(f"{type(exc).__name__}: {exc}")
