"""Refinement of every track as one nonlinear least-squares problem in GTSAM (beyond the paper).

The plain triangulation decides per joint and frame, with RANSAC's hard inlier test. Here a
track's joints over all its frames are solved together:

- every 2D joint of the poses the track came from reprojects to its fixed camera (undistorted
  pixels), under a Huber kernel (others selectable) whose noise follows the detector's confidence;
- every joint moves with nearly constant velocity (second differences, noise scaled with the frame
  interval), a chain that stops at gaps;
- every bone keeps one length over the track: lengths are the median of the initial per-frame
  lengths (optionally left/right symmetric), measured on a first solve without them;
- and whatever factors a research script adds (``extra_factors``, :func:`refine_track`).

Initial values are the robust per-frame triangulation (and the tracker's interpolation where a
frame or joint was missing). Long tracks are solved in overlapping windows, so the graph's size,
and the memory, do not grow with the track; tracks are refined in parallel processes (the GTSAM
wheel holds the GIL). Factor details and defaults: ``factors/`` and :mod:`skeletrack.factors`.

The subpackage, step by step: :mod:`.problem` (a track's data, built from the per-frame results),
:mod:`.graph` (a window's factors and the hook), :mod:`.solve` (Levenberg-Marquardt, two passes, the
result record), :mod:`.parallel` (many tracks, in processes or on an executor).
"""

from .graph import ExtraFactors, WindowKeys, adaptive_acceleration_sigma, bone_lengths
from .parallel import PoolParams, parallel_threshold, refine_tracks
from .params import LAMBDA_UPPER_BOUND, RefinementParams
from .problem import TrackProblem, frame_observations, track_problems
from .solve import RefinementResult, refine_track

__all__ = ["RefinementParams", "RefinementResult", "TrackProblem", "ExtraFactors", "WindowKeys", "PoolParams",
           "bone_lengths", "adaptive_acceleration_sigma", "refine_track", "refine_tracks", "track_problems",
           "frame_observations", "parallel_threshold", "LAMBDA_UPPER_BOUND"]
