"""aniposelib's side of ``anipose_compare.py``: run ``CameraGroup.triangulate_optim`` on one input.

Runs in the separate aniposelib environment (it imports neither skeletrack nor GTSAM), called by
``anipose_compare.py`` through a subprocess; the two exchange ``.npz`` files::

    /work/anipose-venv/bin/python benchmarks/_anipose_worker.py IN.npz OUT.npz

IN.npz: ``K (C, 3, 3)``, ``R (C, 3, 3)``, ``t (C, 3)`` (OpenCV's ``x_cam = R x + t``, metres),
``size (C, 2)`` px, ``points (C, T, J, 2)`` px (NaN where unseen), ``scores (C, T, J)``,
``constraints (B, 2)`` int, ``check_points (N, 3)`` metres, ``options`` (a JSON string of keyword
arguments for ``triangulate_optim``, without ``constraints`` and ``scores``).

OUT.npz: ``points3d (T, J, 3)`` (triangulate_optim's result), ``init3d (T, J, 3)`` (its own
initialisation, ``CameraGroup.triangulate``, or ``triangulate_ransac`` with ``init_ransac``),
``check_px (C, N, 2)`` (``check_points`` projected by the CameraGroup, to check the camera
conversion), ``seconds_total`` (the timed triangulate_optim call; with ``init_ransac``, its two
steps run one after the other as it runs them, since its RANSAC takes minutes and is not timed
twice), ``seconds_init`` (the initialisation alone), ``seconds_warmup`` and ``info`` (JSON:
versions, the keyword arguments in force).
"""

from __future__ import annotations

import inspect
import json
import sys
import time
import warnings

import cv2
import numpy as np


def camera_group(K, R, t, size):
    """aniposelib cameras from OpenCV extrinsics: rvec = Rodrigues(R), tvec = t, no distortion."""
    from aniposelib.cameras import Camera, CameraGroup

    cams = []
    for c, (Kc, Rc, tc, sz) in enumerate(zip(K, R, t, size)):
        rvec = cv2.Rodrigues(np.asarray(Rc, dtype=np.float64))[0].ravel()
        cams.append(Camera(matrix=Kc, dist=np.zeros(5), size=(int(sz[0]), int(sz[1])), rvec=rvec, tvec=tc,
                           name=f"cam_{c + 1:02d}"))
    return CameraGroup(cams)


def _init(cgroup, points, init_ransac):
    """triangulate_optim's own first step, exactly as it does it."""
    C, T, J, _ = points.shape
    shaped = points.reshape(C, T * J, 2)
    if init_ransac:
        p3ds, _, _, _ = cgroup.triangulate_ransac(shaped)
    else:
        p3ds = cgroup.triangulate(shaped)
    return p3ds.reshape(T, J, 3)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: _anipose_worker.py IN.npz OUT.npz", file=sys.stderr)
        return 2
    import aniposelib
    import jax
    import numba
    import scipy

    warnings.filterwarnings("ignore")  # numba's object-mode deprecation notes, one per jitted method
    data = np.load(argv[0])
    K, R, t, size = data["K"], data["R"], data["t"], data["size"]
    points = np.asarray(data["points"], dtype=np.float64)
    scores = np.asarray(data["scores"], dtype=np.float64)
    constraints = np.asarray(data["constraints"], dtype=np.int64).tolist()
    options = json.loads(str(data["options"]))
    cgroup = camera_group(K, R, t, size)
    check_px = cgroup.project(np.asarray(data["check_points"], dtype=np.float64))

    ransac = bool(options.get("init_ransac", False))
    # Warm-up, untimed: JAX compiles the DLT for each input shape it meets (for the plain init, the
    # batched one of this whole input), numba compiles the object-mode residual functions; a
    # 30-frame slice has the same dtypes as the real call.
    t0 = time.perf_counter()
    if not ransac:
        _init(cgroup, points, False)
    n = min(30, points.shape[1])
    cgroup.triangulate_optim(points[:, :n], constraints=constraints, scores=scores[:, :n], **options)
    seconds_warmup = time.perf_counter() - t0

    if not ransac:
        # The call itself; its DLT init (cheap) is timed again alone.
        t0 = time.perf_counter()
        init3d = _init(cgroup, points, False)
        seconds_init = time.perf_counter() - t0
        t0 = time.perf_counter()
        points3d = cgroup.triangulate_optim(points, constraints=constraints, scores=scores, **options)
        seconds_total = time.perf_counter() - t0
    else:
        # RANSAC init takes minutes: triangulate_optim's steps, each timed once (same code path:
        # the optimiser sees only the 2D points RANSAC kept, as triangulate_optim does).
        rest = {k: v for k, v in options.items() if k not in ("init_ransac", "init_progress")}
        C, T, J, _ = points.shape
        t0 = time.perf_counter()
        p3ds, _, p2ds, _ = cgroup.triangulate_ransac(points.reshape(C, T * J, 2))
        seconds_init = time.perf_counter() - t0
        init3d = p3ds.reshape(T, J, 3)
        if np.isfinite(init3d[:, :, 0]).sum() < 20:
            points3d = init3d
        else:
            points3d = cgroup.optim_points(p2ds.reshape(points.shape), init3d, constraints=constraints,
                                           scores=scores, **rest)
        seconds_total = time.perf_counter() - t0

    sig = inspect.signature(cgroup.optim_points).parameters
    in_force = {k: v.default for k, v in sig.items() if v.default is not inspect.Parameter.empty}
    in_force.update(options)
    in_force.pop("scores", None)
    in_force["constraints"] = f"{len(constraints)} bones"
    info = {"aniposelib": aniposelib.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "opencv": cv2.__version__, "numba": numba.__version__, "jax": jax.__version__,
            "python": sys.version.split()[0], "kwargs": in_force, "scores": True}
    np.savez(argv[1], points3d=np.asarray(points3d, dtype=np.float64), init3d=init3d, check_px=check_px,
             seconds_total=seconds_total, seconds_init=seconds_init, seconds_warmup=seconds_warmup,
             info=json.dumps(info, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
