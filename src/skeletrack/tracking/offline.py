"""The offline tracker: Algorithm 2 over a whole sequence.

:func:`track` makes the links frame by frame, gap 1 first for each frame (as
:class:`~skeletrack.tracking.IncrementalTracker` does, which gives the same tracks; see
:mod:`skeletrack.tracking.incremental` for why the order matters with the predicted rule and not
with the speed rule), then culls and filters the chains.
"""

from __future__ import annotations

import logging

import numpy as np

from ..structures import FrameResult, Track, check_fps
from .filters import _final_track
from .linking import _chains, link_offline
from .params import TrackingParams

__all__ = ["track"]

log = logging.getLogger(__name__)


def track(results: list[FrameResult], params: TrackingParams = TrackingParams(),
          fps: float | None = None) -> tuple[list[Track], dict[tuple[int, int], int]]:
    """Link per-frame skeletons into tracks, cull and filter them (offline, Algorithm 2).

    Parameters
    ----------
    results : list of FrameResult (linked in frame order whatever their order here)
    params : TrackingParams
    fps : float, optional
        Frame rate of the sequence (default ``params.fps``).

    Returns
    -------
    tracks : list of Track, ids in the order of their first skeleton
    membership : dict (frame, skeleton index) -> track id, for the skeletons of kept tracks

    Raises
    ------
    ValueError
        ``fps`` is not a positive finite number, or a frame number appears twice in ``results``.
    """
    check_fps(fps, "fps (or None for params.fps)")
    frames = [r.frame for r in results]
    if len(set(frames)) != len(frames):
        numbers, counts = np.unique(frames, return_counts=True)
        repeated, times = numbers[counts > 1][0], counts[counts > 1][0]
        raise ValueError(f"results hold frame {repeated} {times} times; each frame must appear once")
    results = sorted(results, key=lambda r: r.frame)  # linked in frame order, as they come in any order
    frames = [r.frame for r in results]
    points = [r.points for r in results]
    succ, pred = link_offline(frames, points, params, fps)
    tracks, membership = [], {}
    at = {f: i for i, f in enumerate(frames)}
    for tid, chain in enumerate(_chains(frames, points, pred, succ)):
        kept = _final_track(tid, [f for f, _ in chain], np.stack([points[at[f]][k] for f, k in chain]), params,
                            fps, len(frames))
        if kept is None:
            continue
        tracks.append(kept)
        for f, k in chain:
            membership[(f, k)] = tid
    log.info("tracking: %d tracks kept", len(tracks))
    return tracks, membership
