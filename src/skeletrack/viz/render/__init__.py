"""Skeletons drawn over camera images with OpenCV: one camera, a grid of all, a video.

- :mod:`~skeletrack.viz.render.drawing`: the skeletons projected into one camera
  (:func:`render_frame`) or into all of a frame's cameras side by side (:func:`render_grid`), in
  each track's colour (:func:`track_color`);
- :mod:`~skeletrack.viz.render.backgrounds`: the camera images or videos they are drawn over
  (:class:`Backgrounds`);
- :mod:`~skeletrack.viz.render.sequence`: many frames as an MP4 video or PNG files
  (:func:`render_sequence`).
"""

from .backgrounds import IMAGE_SUFFIXES, VIDEO_SUFFIXES, Backgrounds
# plot and rerun draw with the same colours, left side and frame checks.
from .drawing import BACKGROUND_BGR, PALETTE, _check_frames, _left_bones, render_frame, render_grid, track_color
from .sequence import render_sequence

__all__ = [
    "PALETTE",
    "BACKGROUND_BGR",
    "track_color",
    "render_frame",
    "render_grid",
    "render_sequence",
    "Backgrounds",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
]
