import dataclasses
import json

import numpy as np

from skeletrack.association import AssociationParams
from skeletrack.config import Config, update_config
from skeletrack.evaluation import evaluate_scene
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.reconstruction import read_reconstruction, write_reconstruction
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction, write_scene
from skeletrack.synthetic import make_scene
from skeletrack.tracking import TrackingParams


def test_clean_scene_is_recovered_exactly():
    """Issue 2, done-when 3: no detector errors, no noise -> MPJPE < 1 mm and F1 = 1."""
    scene = make_scene("clean", seed=0)
    per_frame_only = dataclasses.replace(Config(), tracking=TrackingParams(enabled=False))
    rec = reconstruct(scene.detections, per_frame_only)
    report = evaluate_scene(rec, truth_reconstruction(scene))
    assert report.mpjpe_m < 1e-3
    assert report.association.f1 == 1.0
    assert report.missed == 0 and report.false_positives == 0


def test_demo_scene_accuracy_golden():
    """Golden figures of the demo scene (measured: 13.83 mm refined, 21.82 mm plain, association F1
    0.99726, IDF1 1.0); they must not get worse than that plus a small margin."""
    scene = make_scene("demo", seed=0)
    truth = truth_reconstruction(scene)
    report = evaluate_scene(reconstruct(scene.detections), truth)
    assert report.mpjpe_m < 0.0142
    assert report.association.f1 > 0.9970
    assert report.missed == 0 and report.false_positives == 0  # every person-frame, nothing else
    if report.identity is not None:  # py-motmetrics installed
        assert report.identity.idf1 == 1.0 and report.identity.num_switches == 0
    plain = evaluate_scene(reconstruct(scene.detections, update_config(Config(), refinement={"enabled": False})), truth)
    assert plain.mpjpe_m < 0.0222 and plain.association.f1 > 0.9970


def test_every_pose_appears_once_in_assignments():
    scene = make_scene("demo", seed=1, frames=10)
    rec = reconstruct(scene.detections)
    rows = {tuple(r) for r in rec.assignments[:, :3].tolist()}
    expected = {(f.frame, c, d) for f in scene.detections for c, p in enumerate(f.poses) for d in range(len(p))}
    assert rows == expected and len(rec.assignments) == len(expected)
    ids = {t.id for t in rec.tracks}
    assert set(rec.assignments[rec.assignments[:, 3] >= 0, 3].tolist()) <= ids


def test_round_trip_through_files(tmp_path):
    scene = make_scene("demo", seed=2, frames=8)
    paths = write_scene(scene, tmp_path / "project")
    rig = read_calibration(paths["calibration"])
    seq = read_detections(paths["detections"], rig)
    assert seq.rig.names == scene.rig.names and seq.frames == scene.frames
    for a, b in zip(seq, scene.detections):
        for pa, pb in zip(a.poses, b.poses):
            np.testing.assert_allclose(pa, pb, atol=1e-3, equal_nan=True)
    rec = reconstruct(seq)
    out = write_reconstruction(rec, tmp_path / "out.json")
    doc = json.loads(out.read_text())
    assert doc["schema"] == "skeletrack.reconstruction/1" and doc["units"] == "m"
    assert set(doc) >= {"skeleton", "cameras", "frames", "tracks", "assignments"}
    assert doc["skeleton"]["joints"][0] == "Nose" and doc["cameras"] == list(rig.names)
    back = read_reconstruction(out)
    assert back.frames == rec.frames and len(back.tracks) == len(rec.tracks)
    for t0, t1 in zip(rec.tracks, back.tracks):
        np.testing.assert_allclose(t0.points, t1.points, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(back.assignments, rec.assignments)


def test_config_is_used():
    scene = make_scene("demo", seed=0, frames=5)
    strict = dataclasses.replace(Config(), association=AssociationParams(tau_m=1e-4))
    rec = reconstruct(scene.detections, strict)
    assert len(rec.tracks) == 0  # nothing is that consistent with detector noise
    assert np.all(rec.assignments[:, 3] == -1)
