"""Pictures of a reconstruction: skeletons over camera images, plots, a Rerun recording.

- :mod:`~skeletrack.viz.render` (OpenCV only): :func:`render_frame` one camera,
  :func:`render_grid` every camera of a frame, :func:`render_sequence` an MP4 video or PNG files,
  over blank pictures or the cameras' images or videos (:class:`Backgrounds`).
- :mod:`~skeletrack.viz.plot` (matplotlib, ``pip install "skeletrack[viz]"``, imported only when a
  plot is made): 3D skeletons, top-view trajectories, a timeline of tracks and cameras, and
  per-part errors of an evaluation.
- :mod:`~skeletrack.viz.rerun` (``pip install "skeletrack[rerun]"``): :func:`record_rerun` writes an
  ``.rrd`` recording of cameras, 3D skeletons and 2D poses for the Rerun viewer.

A track has the same colour everywhere (:func:`track_color`). viz uses only the bottom layer
(``structures``, ``camera``, ``skeleton``, ``io``).
"""

from .plot import plot_part_errors, plot_skeletons_3d, plot_timeline, plot_trajectories, track_roots
from .render import (
    BACKGROUND_BGR,
    PALETTE,
    Backgrounds,
    render_frame,
    render_grid,
    render_sequence,
    track_color,
)
from .rerun import record_rerun

__all__ = [
    "PALETTE",
    "BACKGROUND_BGR",
    "track_color",
    "render_frame",
    "render_grid",
    "render_sequence",
    "Backgrounds",
    "track_roots",
    "plot_skeletons_3d",
    "plot_trajectories",
    "plot_timeline",
    "plot_part_errors",
    "record_rerun",
]
