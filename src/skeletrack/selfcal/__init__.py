"""Self-calibration and synchronisation of a rig from the people it sees.

The public calls::

    from skeletrack.selfcal import calibrate, apply_time_offsets
    result = calibrate(detections, sync=True)          # detections.rig: the starting calibration
    print(result.format())                             # per camera: moved, reprojection, held
    write_calibration_toml(result.rig, "refined.toml") # with time_offset_frames when synced
    synced = apply_time_offsets(with_rig(detections, result.rig))  # frames in camera 1's timeline

Modules: :mod:`.tracklets` (per-camera 2D tracklets), :mod:`.matching` and :mod:`.epipolar`
(cross-view matching by accumulated costs), :mod:`.sync` (time offsets), :mod:`.bundle` (the GTSAM
bundle adjustment), :mod:`.report` (result records, gauge-free rig comparison) and
:mod:`.calibration` (the orchestration). The method: ``docs/calibration.md``.
"""

from .bundle import SELFCAL_FAMILIES
from .calibration import calibrate
from .params import SelfCalParams
from .report import CameraReport, SelfCalResult, align_reconstruction, align_rig, rig_errors, transform_rig, umeyama
from .sync import apply_time_offsets, assignments_in_first_timeline, estimate_offsets, with_rig

__all__ = ["calibrate", "SelfCalParams", "SelfCalResult", "CameraReport", "apply_time_offsets", "estimate_offsets",
           "with_rig", "assignments_in_first_timeline", "align_rig", "align_reconstruction", "rig_errors", "transform_rig", "umeyama",
           "SELFCAL_FAMILIES"]

