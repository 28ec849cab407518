"""Outputs for other tools: OpenSim ``.trc``, ``.c3d``, long-format ``.csv`` and ``.npz`` arrays.

Every file is written atomically (a temporary file in the same folder, then ``os.replace``): an
interrupted run leaves the old file or none. Coordinates are the reconstruction's, metres in the
calibration's world frame (z up), except where a format's module says otherwise. Time is
``frame / fps`` with the input's frame numbers everywhere, so the files of one run agree.

One module per format family, each with its file layout in its docstring:
:mod:`~skeletrack.io.export.trc` (OpenSim), :mod:`~skeletrack.io.export.pose2sim` (a Pose2Sim
project's ``pose-3d/``), :mod:`~skeletrack.io.export.c3d`, :mod:`~skeletrack.io.export.csvfile`
(long-format CSV, also frame by frame) and :mod:`~skeletrack.io.export.npz`; what they share (the
point table of all tracks on one frame grid) is in :mod:`~skeletrack.io.export.common`, the atomic
writes in ``skeletrack.io._util``.
"""

from .._util import atomic_write_bytes
from .c3d import C3dData, read_c3d, write_c3d
from .common import PointTable, point_table
from .csvfile import CsvStream, read_csv, write_csv
from .npz import read_npz, write_npz
from .pose2sim import pose2sim_persons, write_pose2sim_outputs
from .trc import POSE2SIM_MARKERS, TRC_FROM_WORLD, TrcData, read_trc, write_trc, write_trc_files

__all__ = [
    "TRC_FROM_WORLD",
    "POSE2SIM_MARKERS",
    "PointTable",
    "TrcData",
    "C3dData",
    "point_table",
    "atomic_write_bytes",
    "write_trc",
    "write_trc_files",
    "read_trc",
    "write_c3d",
    "read_c3d",
    "write_csv",
    "CsvStream",
    "read_csv",
    "write_npz",
    "read_npz",
    "write_pose2sim_outputs",
    "pose2sim_persons",
]
