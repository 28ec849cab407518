"""Associate and triangulate the 2D poses of one frame, then look at the result.

Run: python examples/triangulate_one_frame.py
"""

import numpy as np

from skeletrack.association import associate_frame
from skeletrack.structures import JointStatus
from skeletrack.synthetic import make_scene

# A synthetic frame: 4 people walking, 5 cameras, a detector with noise and errors.
scene = make_scene("lab", seed=0, frames=1)
frame = scene.detections[scene.frames[0]]
print(f"{frame.num_poses} 2D poses in {len(scene.rig)} cameras")

result = associate_frame(scene.rig, scene.skeleton, frame)
print(f"{result.num_skeletons} skeletons")
for k in range(result.num_skeletons):
    ok = result.status[k] == JointStatus.OK
    views = [c for c, labels in enumerate(result.labels) if k in labels]
    print(f"  skeleton {k}: {ok.sum()} joints, seen by cameras {views}, "
          f"mean reprojection error {np.nanmean(result.reproj_px[k]):.1f} px")

# Compare with the truth: each true person's nearest skeleton.
truth = scene.truth[frame.frame]
for pid, X in zip(truth.person_ids, truth.points):
    err = np.nanmean(np.linalg.norm(result.points - X, axis=-1), axis=1)
    print(f"  person {pid}: nearest skeleton {int(np.argmin(err))}, mean joint error {err.min() * 1e3:.0f} mm")
