"""aniposelib's side of ``selfcal_oracle.py``: ``CameraGroup.bundle_adjust_iter`` on given 2D points.

Runs in the separate aniposelib environment (it imports neither skeletrack nor GTSAM), called by
``selfcal_oracle.py`` through a subprocess; the two exchange ``.npz`` files::

    /work/anipose-venv/bin/python benchmarks/_anipose_calibrate_worker.py IN.npz OUT.npz

IN.npz: ``K (C, 3, 3)``, ``R (C, 3, 3)``, ``t (C, 3)`` (the starting cameras, OpenCV's
``x_cam = R x + t``, metres), ``size (C, 2)`` px, ``points (C, N, 2)`` undistorted px (NaN where a
camera does not see point n), ``variants`` (a JSON list of ``{"name": ..., "kwargs": {...}}``,
keyword arguments of ``bundle_adjust_iter``).

OUT.npz, per variant ``v`` (its position in the list): ``K_v (C, 3, 3)``, ``R_v (C, 3, 3)``,
``t_v (C, 3)``, ``dist_v (C, 5)`` (the adjusted cameras), ``seconds_v`` (the call), ``error_v``
(its returned median reprojection error, px); and ``info`` (JSON: versions, the keyword arguments
in force). Every variant starts from the same cameras, with NumPy's global generator seeded at 0
(``resample_points`` draws from it).
"""

from __future__ import annotations

import inspect
import json
import sys
import time
import warnings

import cv2
import numpy as np

from _anipose_worker import camera_group


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: _anipose_calibrate_worker.py IN.npz OUT.npz", file=sys.stderr)
        return 2
    import aniposelib
    import scipy
    from aniposelib.cameras import CameraGroup

    warnings.filterwarnings("ignore")  # numba's object-mode deprecation notes
    data = np.load(argv[0])
    K, R, t, size = data["K"], data["R"], data["t"], data["size"]
    points = np.asarray(data["points"], dtype=np.float64)
    variants = json.loads(str(data["variants"]))
    defaults = {k: v.default for k, v in inspect.signature(CameraGroup.bundle_adjust_iter).parameters.items()
                if v.default is not inspect.Parameter.empty}
    out, info = {}, {"aniposelib": aniposelib.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
                     "opencv": cv2.__version__, "variants": []}
    for v, variant in enumerate(variants):
        cgroup = camera_group(K, R, t, size)
        np.random.seed(0)
        t0 = time.perf_counter()
        error = cgroup.bundle_adjust_iter(points, **variant["kwargs"])
        out[f"seconds_{v}"] = time.perf_counter() - t0
        out[f"error_{v}"] = float(error)
        out[f"K_{v}"] = np.stack([np.asarray(c.get_camera_matrix(), dtype=np.float64) for c in cgroup.cameras])
        out[f"R_{v}"] = np.stack([cv2.Rodrigues(np.asarray(c.get_rotation(), dtype=np.float64))[0]
                                  for c in cgroup.cameras])
        out[f"t_{v}"] = np.stack([np.asarray(c.get_translation(), dtype=np.float64) for c in cgroup.cameras])
        out[f"dist_{v}"] = np.stack([np.asarray(c.get_distortions(), dtype=np.float64).ravel()[:5]
                                     for c in cgroup.cameras])
        info["variants"].append({"name": variant["name"], "kwargs": {**defaults, **variant["kwargs"]}})
    np.savez(argv[1], info=json.dumps(info), **out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
