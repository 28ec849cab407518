"""Tracking skeletons through time, filling gaps, filtering (paper 3.3, Algorithm 2).

One module per part, in the order a skeleton meets them:

- :mod:`~skeletrack.tracking.params`: :class:`TrackingParams`, the stage's parameters;
- :mod:`~skeletrack.tracking.linking`: the links between frames (Eq. 12, tau_S) and
  :func:`link_offline`, the paper's offline order;
- :mod:`~skeletrack.tracking.filters`: the cull of short or sparse tracks and the filters of a
  linked track (:func:`postprocess_track`);
- :mod:`~skeletrack.tracking.offline`: :func:`track`, a whole sequence at once;
- :mod:`~skeletrack.tracking.incremental`: :class:`IncrementalTracker`, frame by frame and, if
  asked, in bounded memory; it gives the same tracks as :func:`track`.
"""

from .filters import postprocess_track
from .incremental import IncrementalTracker, ReleasedFrame, TrackerFootprint
from .linking import link_offline, skeleton_cost
from .offline import track
from .params import TrackingParams

__all__ = ["TrackingParams", "track", "link_offline", "IncrementalTracker", "ReleasedFrame",
           "TrackerFootprint", "postprocess_track", "skeleton_cost"]
