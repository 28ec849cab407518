"""Write a synthetic Pose2Sim project, reconstruct it from disk and score it against its truth.

Run: python examples/reconstruct_and_evaluate.py [OUT_DIR]
"""

import sys
import tempfile
from pathlib import Path

from skeletrack.config import Config
from skeletrack.evaluation import evaluate_files
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.reconstruction import write_reconstruction
from skeletrack.pipeline import reconstruct
from skeletrack.project import write_scene
from skeletrack.synthetic import make_scene

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="skeletrack-example-"))
paths = write_scene(make_scene("demo", seed=0, frames=30), out)  # calibration/, pose/, truth.json

rig = read_calibration(paths["calibration"])  # format recognised from the content
detections = read_detections(paths["detections"], rig)  # one folder of OpenPose JSON per camera
rec = reconstruct(detections, Config())
write_reconstruction(rec, out / "reconstruction.json")
print(evaluate_files(out / "reconstruction.json", paths["truth"]))
