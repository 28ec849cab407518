"""Tests of skeletrack.metrics.identity: MOTA, IDF1, ID switches and fragmentations via py-motmetrics."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("motmetrics")

from skeletrack.metrics import (  # noqa: E402
    IdentityScores,
    hip_indices,
    identity_scores,
    identity_scores_from_reconstructions,
)
from skeletrack.skeleton import get_skeleton  # noqa: E402
from skeletrack.structures import Reconstruction, Track  # noqa: E402

SHELF = get_skeleton("shelf14")
BODY = SHELF.reference_pose()  # (14, 3) metres, every joint defined
HIPS = hip_indices(SHELF)
T = 10


def body_at(x: float, y: float = 0.0) -> np.ndarray:
    """The reference body standing at (x, y), (14, 3) metres."""
    return BODY + np.array([x, y, 0.0])


def walk(x0: float, frames=range(T), step_m: float = 0.05) -> dict[int, np.ndarray]:
    """One person walking along +x: frame -> (14, 3)."""
    return {t: body_at(x0 + step_m * t) for t in frames}


def frames_of(people: dict[int, dict[int, np.ndarray]], frames=range(T)) -> dict:
    """{id: {frame: (J, 3)}} -> {frame: (ids (K,), points (K, J, 3))} over ``frames``."""
    out = {}
    for t in frames:
        ids = [i for i, track in people.items() if t in track]
        pts = [people[i][t] for i in ids]
        out[t] = (np.array(ids, dtype=np.int64), np.stack(pts) if pts else np.zeros((0, 14, 3)))
    return out


def two_people() -> dict:
    """Truth: people 7 and 8, 3 m apart, over T frames."""
    return frames_of({7: walk(0.0), 8: walk(3.0)})


# ----------------------------------------------------------------------------- scores


def test_perfect_tracks():
    truth = two_people()
    pred = frames_of({1: {t: p + 0.02 for t, p in walk(0.0).items()}, 2: walk(3.0)})
    s = identity_scores(pred, truth)
    assert isinstance(s, IdentityScores)
    assert (s.idf1, s.idp, s.idr, s.mota) == (1.0, 1.0, 1.0, 1.0)
    assert s.num_switches == s.num_fragmentations == s.num_false_positives == s.num_misses == 0
    assert (s.num_objects, s.num_predictions, s.num_unique_objects, s.num_frames) == (2 * T, 2 * T, 2, T)
    assert (s.mostly_tracked, s.mostly_lost) == (2, 0)
    # Person 1 is off by 0.02 m on every axis, person 2 exact: MOTP is the mean over the 2T pairs.
    assert s.motp_m == pytest.approx(0.02 * np.sqrt(3) / 2)
    assert s.switches_per_1000 == 0.0


def test_swapped_ids_count_two_switches_and_idf1_by_hand():
    # The ids swap at frame 6 of 10. motmetrics counts a switch for each true person (2), not one
    # per swap event; the transfer (seen from the predictions) is not added to the switches.
    truth = two_people()
    a, b = walk(0.0), walk(3.0)
    pred = frames_of({1: {t: (a if t < 6 else b)[t] for t in range(T)},
                      2: {t: (b if t < 6 else a)[t] for t in range(T)}})
    s = identity_scores(pred, truth)
    assert s.num_switches == 2
    assert s.num_fragmentations == 0
    # Best one-to-one id matching: 7<->1 and 8<->2 agree for 6 frames each, so IDTP = 12 of 20
    # person-frames on either side: IDF1 = 2 * 12 / (20 + 20).
    assert (s.idtp, s.idfp, s.idfn) == (12, 8, 8)
    assert s.idf1 == pytest.approx(0.6)
    assert s.idp == pytest.approx(0.6) and s.idr == pytest.approx(0.6)
    assert s.mota == pytest.approx(1 - 2 / 20)
    assert s.switches_per_1000 == pytest.approx(100.0)


def test_swap_within_the_gate_is_not_a_switch():
    # motmetrics keeps an established pairing while it stays within the gate: people 0.3 m apart
    # with a 0.5 m gate swap ids unnoticed (IDF1 too, as every pair is within the gate).
    truth = frames_of({7: walk(0.0), 8: walk(0.3)})
    a, b = walk(0.0), walk(0.3)
    pred = frames_of({1: {t: (a if t < 6 else b)[t] for t in range(T)},
                      2: {t: (b if t < 6 else a)[t] for t in range(T)}})
    loose = identity_scores(pred, truth, gate_m=0.5)
    assert loose.num_switches == 0 and loose.idf1 == 1.0
    assert loose.motp_m == pytest.approx(0.3 * 4 / 10)
    tight = identity_scores(pred, truth, gate_m=0.2)
    assert tight.num_switches == 2 and tight.idf1 == pytest.approx(0.6)


def test_gap_is_a_fragmentation_and_a_lost_end_is_not():
    truth = frames_of({7: walk(0.0)})
    gap = frames_of({1: {t: p for t, p in walk(0.0).items() if t not in (4, 5)}})
    s = identity_scores(gap, truth)
    assert (s.num_fragmentations, s.num_misses, s.num_switches) == (1, 2, 0)
    assert s.mota == pytest.approx(1 - 2 / T)
    assert s.idf1 == pytest.approx(2 * 8 / (10 + 8))

    lost = frames_of({1: {t: p for t, p in walk(0.0).items() if t < 7}})
    s = identity_scores(lost, truth)
    assert (s.num_fragmentations, s.num_misses) == (0, 3)


def test_gap_resumed_under_a_new_id_is_a_fragmentation_and_a_switch():
    truth = frames_of({7: walk(0.0)})
    person = walk(0.0)
    pred = frames_of({1: {t: person[t] for t in range(4)}, 2: {t: person[t] for t in range(6, T)}})
    s = identity_scores(pred, truth)
    assert (s.num_fragmentations, s.num_switches, s.num_misses) == (1, 1, 2)
    assert s.idtp == 4  # the longer half, frames 6-9


def test_false_positive_track():
    truth = frames_of({7: walk(0.0)})
    pred = frames_of({1: walk(0.0), 2: walk(5.0)})
    s = identity_scores(pred, truth)
    assert (s.num_false_positives, s.num_misses, s.num_switches) == (T, 0, 0)
    assert (s.num_objects, s.num_predictions) == (T, 2 * T)
    assert s.mota == pytest.approx(0.0)
    assert s.idp == pytest.approx(0.5) and s.idr == 1.0
    assert s.idf1 == pytest.approx(2 * T / (T + 2 * T))


def test_predictions_beyond_the_gate_are_misses_and_false_positives():
    truth = frames_of({7: walk(0.0)})
    pred = frames_of({1: {t: p + [0.6, 0.0, 0.0] for t, p in walk(0.0).items()}})
    s = identity_scores(pred, truth, gate_m=0.5)
    assert (s.num_misses, s.num_false_positives, s.num_detections) == (T, T, 0)
    assert s.mota == pytest.approx(-1.0)
    assert s.idf1 == 0.0 and s.mostly_lost == 1
    assert np.isnan(s.motp_m)
    # The gate is inclusive, like match_skeletons'.
    s = identity_scores(pred, truth, gate_m=0.6 + 1e-9)
    assert (s.num_misses, s.num_false_positives) == (0, 0)
    assert s.motp_m == pytest.approx(0.6)


def test_missing_frames_and_frames_outside_the_truth():
    truth = frames_of({7: walk(0.0)})
    pred = {t: v for t, v in frames_of({1: walk(0.0)}).items() if t != 3}
    pred[99] = (np.array([5]), body_at(9.0)[None])  # not a truth frame: ignored
    s = identity_scores(pred, truth)
    assert (s.num_misses, s.num_false_positives, s.num_frames) == (1, 0, T)


def test_no_shared_frame_warns(caplog):
    truth = frames_of({7: walk(0.0)})
    pred = {t + 100: v for t, v in frames_of({1: walk(0.0)}).items()}
    with caplog.at_level(logging.WARNING, logger="skeletrack.metrics.identity"):
        s = identity_scores(pred, truth)
    assert s.num_misses == T
    assert "share no frame" in caplog.text


def test_nan_joints_use_the_joints_present_in_both():
    truth = frames_of({7: walk(0.0)})
    half = {t: p.copy() for t, p in walk(0.0).items()}
    for p in half.values():
        p[:7] = np.nan  # the first half of the joints missing
        p[7:] += [0.1, 0.0, 0.0]
    s = identity_scores(frames_of({1: half}), truth)
    assert (s.mota, s.num_misses) == (1.0, 0)
    assert s.motp_m == pytest.approx(0.1)

    blank = {t: np.full((14, 3), np.nan) for t in range(T)}  # no joint in common: cannot match
    s = identity_scores(frames_of({1: blank}), truth)
    assert (s.num_misses, s.num_false_positives) == (T, T)


def test_root_distance_against_mean_joint():
    truth = frames_of({7: walk(0.0)})
    # The hips are right and every other joint is 1 m off: far by the mean per-joint distance,
    # exact by the root.
    wrong_limbs = {}
    for t, p in walk(0.0).items():
        q = p + [1.0, 0.0, 0.0]
        q[list(HIPS)] = p[list(HIPS)]
        wrong_limbs[t] = q
    pred = frames_of({1: wrong_limbs})
    by_joints = identity_scores(pred, truth, distance="mean_joint")
    assert (by_joints.num_misses, by_joints.num_false_positives) == (T, T)
    by_root = identity_scores(pred, truth, distance="root", hip_joints=HIPS)
    assert (by_root.num_misses, by_root.num_false_positives, by_root.mota) == (0, 0, 1.0)
    assert by_root.motp_m == pytest.approx(0.0)
    assert by_root.distance == "root"
    # Without hip_joints the root is the mean of all joints: 12 of 14 joints 1 m off.
    by_centroid = identity_scores(pred, truth, distance="root", gate_m=1.0)
    assert by_centroid.motp_m == pytest.approx(12 / 14)


def test_root_falls_back_to_all_joints_when_the_hips_are_missing():
    no_hips = {t: p.copy() for t, p in walk(0.0).items()}
    for p in no_hips.values():
        p[list(HIPS)] = np.nan
    truth = frames_of({7: no_hips})
    pred = frames_of({1: {t: p + [0.0, 0.2, 0.0] for t, p in no_hips.items()}})
    s = identity_scores(pred, truth, distance="root", hip_joints=HIPS)
    assert s.num_misses == 0
    assert s.motp_m == pytest.approx(0.2)


def test_empty_frames_and_no_truth_at_all():
    truth = {t: (np.zeros(0, dtype=np.int64), np.zeros((0, 14, 3))) for t in range(3)}
    s = identity_scores(frames_of({1: walk(0.0)}, range(3)), truth)
    assert (s.num_false_positives, s.num_objects, s.idf1) == (3, 0, 0.0)
    assert np.isnan(s.mota) and np.isnan(s.switches_per_1000)
    s = identity_scores({}, {0: ([], [])})
    assert s.num_frames == 1 and s.num_objects == 0


def test_to_dict_and_format():
    s = identity_scores(frames_of({1: walk(0.0)}), frames_of({7: walk(0.0)}))
    d = s.to_dict()
    assert d["idf1"] == 1.0 and d["num_switches"] == 0 and d["switches_per_1000"] == 0.0
    assert d["distance"] == "mean_joint" and d["gate_m"] == 0.5
    assert all(isinstance(v, (int, float, str)) for v in d.values())
    text = s.format()
    assert "IDF1 100.0 %" in text and "ID switches 0" in text and "per 1,000 person-frames" in text


def test_rejects_bad_input():
    truth = frames_of({7: walk(0.0)})
    with pytest.raises(ValueError, match="gate_m"):
        identity_scores(truth, truth, gate_m=0.0)
    with pytest.raises(ValueError, match="gate_m"):
        identity_scores(truth, truth, gate_m=None)
    with pytest.raises(ValueError, match="distance must be one of"):
        identity_scores(truth, truth, distance="centroid")
    with pytest.raises(ValueError, match="at least one frame"):
        identity_scores(truth, {})
    with pytest.raises(ValueError, match=r"pred\[0\] ids must be unique"):
        identity_scores({0: (np.array([1, 1]), np.stack([BODY, BODY]))}, truth)
    with pytest.raises(ValueError, match=r"pred\[0\] has 1 ids for 2 skeletons"):
        identity_scores({0: (np.array([1]), np.stack([BODY, BODY]))}, truth)
    with pytest.raises(ValueError, match=r"pred\[0\] points must be \(K, 14, 3\)"):
        identity_scores({0: (np.array([1]), np.zeros((1, 17, 3)))}, truth)
    with pytest.raises(ValueError, match="ids must be integers"):
        identity_scores({0: (np.array([1.5]), BODY[None])}, truth)
    with pytest.raises(ValueError, match="hip_joints"):
        identity_scores(truth, truth, distance="root", hip_joints=[20])


# ----------------------------------------------------------------------------- reconstructions


def reconstruction(skeleton, tracks: dict[int, dict[int, np.ndarray]], frames=range(T)) -> Reconstruction:
    made = [Track(i, np.array(sorted(tr), dtype=np.int64), np.stack([tr[t] for t in sorted(tr)]))
            for i, tr in tracks.items()]
    return Reconstruction(skeleton, ("cam0",), list(frames), made, np.zeros((0, 4), dtype=np.int64))


def test_from_reconstructions_matches_the_mappings():
    truth_rec = reconstruction(SHELF, {7: walk(0.0), 8: walk(3.0)})
    person = walk(0.0)
    rec = reconstruction(SHELF, {1: {t: person[t] for t in range(4)},
                                 2: {t: person[t] for t in range(6, T)},
                                 3: walk(3.0)})
    s = identity_scores_from_reconstructions(rec, truth_rec, gate_m=0.3)
    assert s == identity_scores(rec.by_frame(), truth_rec.by_frame(), gate_m=0.3)
    assert (s.num_switches, s.num_fragmentations, s.num_misses, s.num_objects) == (1, 1, 2, 2 * T)


def test_from_reconstructions_root_uses_the_layout_hips():
    truth_rec = reconstruction(SHELF, {7: walk(0.0)})
    moved = {}
    for t, p in walk(0.0).items():
        q = p + [1.0, 0.0, 0.0]
        q[list(HIPS)] = p[list(HIPS)]
        moved[t] = q
    s = identity_scores_from_reconstructions(reconstruction(SHELF, {1: moved}), truth_rec, distance="root")
    assert s.num_misses == 0 and s.motp_m == pytest.approx(0.0)


def test_from_reconstructions_rejects_other_layouts():
    body25 = get_skeleton("body25")
    rec = reconstruction(body25, {1: {t: np.zeros((25, 3)) for t in range(T)}})
    with pytest.raises(ValueError, match="share a joint layout.*body25.*shelf14"):
        identity_scores_from_reconstructions(rec, reconstruction(SHELF, {7: walk(0.0)}))


# ----------------------------------------------------------------------------- optional dependency


def test_missing_motmetrics_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "motmetrics", None)
    truth = frames_of({7: walk(0.0)})
    with pytest.raises(ImportError, match=r'pip install "skeletrack\[eval\]"'):
        identity_scores(truth, truth)


def test_metrics_package_imports_without_motmetrics():
    code = ("import sys; sys.modules['motmetrics'] = None; import skeletrack.metrics as m; "
            "assert 'pandas' not in sys.modules; print(m.identity_scores.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "identity_scores"


def test_shelf_identity_of_a_partial_run_counts_only_its_frames():
    import sys as _sys
    from pathlib import Path as _Path

    _sys.path.insert(0, str(_Path(__file__).parent))
    from helpers import data_dir

    root = data_dir()
    if root is None or not (root / "shelf" / "4da").is_dir():
        pytest.skip("Shelf data not present")
    from skeletrack.config import Config, apply_overrides
    from skeletrack.evaluation import evaluate_shelf
    from skeletrack.io import read_calibration, read_detections
    from skeletrack.pipeline import reconstruct

    shelf = root / "shelf" / "4da"
    rig = read_calibration(shelf / "calibration.json")
    seq = read_detections(shelf / "detection", rig).select(range(100))
    rec = reconstruct(seq, apply_overrides(Config(), ["refinement.enabled=false"]))
    ident = evaluate_shelf(rec, shelf / "gt.txt").identity_annotated
    assert ident.num_frames == 100
    assert ident.num_misses < 0.05 * ident.num_objects  # before the fix: 332 misses of 510 objects


def test_cli_evaluate_takes_the_head_model(tmp_path):
    import sys as _sys
    from pathlib import Path as _Path

    _sys.path.insert(0, str(_Path(__file__).parent))
    from helpers import data_dir

    root = data_dir()
    if root is None or not (root / "shelf" / "4da").is_dir():
        pytest.skip("Shelf data not present")
    shelf = root / "shelf" / "4da"
    out = tmp_path / "shelf.json"
    run = lambda *a: subprocess.run([sys.executable, "-m", "skeletrack", *a], capture_output=True, text=True)
    r = run("reconstruct", "--calibration", str(shelf / "calibration.json"), "--detections", str(shelf / "detection"),
            "--frames", "0:60", "--no-refine", "-o", str(out), "-q")
    assert r.returncode == 0, r.stderr
    facing = run("evaluate", str(out), "--truth", str(shelf / "gt.txt"))
    axis = run("evaluate", str(out), "--truth", str(shelf / "gt.txt"), "--head", "axis")
    assert facing.returncode == axis.returncode == 0, facing.stderr + axis.stderr
    heads = [[ln for ln in r.stdout.splitlines() if ln.startswith("Head")] for r in (facing, axis)]
    assert heads[0] and len(heads[0]) == len(heads[1])
    assert heads[0] != heads[1]  # the head model changes the head's PCP
