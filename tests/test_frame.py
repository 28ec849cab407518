"""The per-frame step (skeletrack.frame): one frame's poses to its skeletons, end to end."""

import networkx as nx
import numpy as np
import pytest

from skeletrack.association import AssociationParams
from skeletrack.costs import PoseViews
from skeletrack.frame import FrameParams, associate_views, reconstruct_frame
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import FrameDetections, check_keypoints

from helpers import place, project_all, ring_rig

SK = get_skeleton("body25")


def people(n, rng):
    rng = np.random.default_rng(rng)
    out = []
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(0, 1)
    for i, a in enumerate(angles):
        body = SK.reference_pose() * rng.uniform(0.9, 1.1)
        body += rng.normal(scale=0.01, size=body.shape)
        out.append(place(body, 1.8 * np.cos(a), 1.8 * np.sin(a), rng.uniform(0, 2 * np.pi)))
    return out


def shuffled_frame(rig, truth, rng, noise_px=0.0):
    rng = np.random.default_rng(rng)
    poses, ids = [], []
    for kp in project_all(rig, truth, rng=rng, noise_px=noise_px):
        order = rng.permutation(len(kp))
        poses.append(kp[order])
        ids.append(order)
    return FrameDetections(0, tuple(poses)), ids


def consistent(result, ids):
    """Every person maps to one skeleton and every skeleton to one person."""
    pairs = {(int(p), int(k)) for lab, idc in zip(result.labels, ids) for p, k in zip(idc, lab)}
    persons = {p for p, _ in pairs}
    return len(pairs) == len(persons) and len({k for _, k in pairs}) == len(persons) and all(k >= 0 for _, k in pairs)


@pytest.mark.parametrize("seed", range(3))
def test_clean_scene_is_recovered_exactly(seed):
    rig = ring_rig(5)
    truth = people(4, seed)
    frame, ids = shuffled_frame(rig, truth, seed)
    result = reconstruct_frame(rig, SK, frame)
    assert result.num_skeletons == 4
    assert consistent(result, ids)
    for lab, idc in zip(result.labels, ids):
        for p, k in zip(idc, lab):
            np.testing.assert_allclose(result.points[k], truth[p], atol=1e-6)


def test_noisy_scene_associates_and_is_accurate():
    rig = ring_rig(5)
    truth = people(4, 7)
    frame, ids = shuffled_frame(rig, truth, 7, noise_px=2.0)
    result = reconstruct_frame(rig, SK, frame)
    assert consistent(result, ids)
    err = [np.nanmean(np.linalg.norm(result.points[k] - truth[p], axis=1))
           for p, k in zip(ids[0], result.labels[0])]
    assert max(err) < 0.03


def test_labels_are_connected_components_and_one_pose_per_camera():
    rig = ring_rig(5)
    truth = people(4, 3)
    frame, _ = shuffled_frame(rig, truth, 3, noise_px=1.0)
    views = PoseViews.from_frame(rig, frame.poses, 25)
    assoc = associate_views(rig, SK, views, FrameParams(association=AssociationParams(split_rule=False)))
    comps = {frozenset(c) for c in nx.connected_components(assoc.graph)}
    assert comps == {frozenset(m.tolist()) for m in assoc.groups.values()}
    for members in assoc.groups.values():
        cams = views.cam[members]
        assert len(set(cams.tolist())) == len(cams)


def test_split_pose_is_rejoined_only_with_the_split_rule():
    rig = ring_rig(5)
    truth = people(3, 11)
    frame, ids = shuffled_frame(rig, truth, 11)
    # Split person 0 in camera 2 into an upper-body and a lower-body pose.
    poses = list(frame.poses)
    d = int(np.flatnonzero(ids[2] == 0)[0])
    whole = poses[2][d]
    upper, lower = whole.copy(), whole.copy()
    legs = [8, 9, 10, 11, 12, 13, 14, 19, 20, 21, 22, 23, 24]
    upper[legs] = [0, 0, 0]
    lower[[j for j in range(25) if j not in legs]] = [0, 0, 0]
    poses[2] = np.concatenate([np.delete(poses[2], d, axis=0), upper[None], lower[None]])
    split_frame = FrameDetections(0, tuple(check_keypoints(p, 25) for p in poses))
    with_rule = reconstruct_frame(rig, SK, split_frame, FrameParams(association=AssociationParams(split_rule=True)))
    labels = with_rule.labels[2]
    assert labels[-1] == labels[-2] >= 0  # both parts joined person 0's skeleton
    np.testing.assert_allclose(with_rule.points[labels[-1]], truth[0], atol=1e-6)
    without = reconstruct_frame(rig, SK, split_frame, FrameParams(association=AssociationParams(split_rule=False)))
    assert without.labels[2][-1] != without.labels[2][-2]


def test_empty_and_single_camera_frames():
    rig = ring_rig(3)
    empty = FrameDetections(5, tuple(np.zeros((0, 25, 3)) for _ in rig))
    result = reconstruct_frame(rig, SK, empty)
    assert result.num_skeletons == 0 and all(len(lab) == 0 for lab in result.labels)
    truth = people(2, 0)
    kp = project_all(rig, truth)
    only_one = FrameDetections(6, (kp[0], np.zeros((0, 25, 3)), np.zeros((0, 25, 3))))
    result = reconstruct_frame(rig, SK, only_one)
    assert result.num_skeletons == 0 and result.labels[0].tolist() == [-1, -1]


def test_wrong_camera_count_is_an_error():
    rig = ring_rig(3)
    with pytest.raises(ValueError, match="3 cameras|rig has 3"):
        reconstruct_frame(rig, SK, FrameDetections(0, (np.zeros((0, 25, 3)),)))


def test_params_validation():
    with pytest.raises(ValueError, match="tau_m"):
        AssociationParams(tau_m=-1)
    with pytest.raises(ValueError, match="min_shared_joints"):
        AssociationParams(min_shared_joints=0)
    with pytest.raises(ValueError, match="guide_gate_m"):
        FrameParams(guide_gate_m=0)


def test_frames_freeze_old_objects_only_while_a_frame_is_associated(monkeypatch):
    import gc

    from skeletrack import frame
    from skeletrack.pipeline import per_frame
    from skeletrack.synthetic import make_scene

    scene = make_scene("demo", seed=0, frames=3)
    assert gc.get_freeze_count() == 0
    seen = []
    real = frame.associate_views  # what reconstruct_frame calls for each frame
    monkeypatch.setattr(frame, "associate_views", lambda *a, **k: (seen.append(gc.get_freeze_count()), real(*a, **k))[1])
    frames = per_frame(scene.detections)
    next(frames)
    assert gc.get_freeze_count() == 0  # nothing frozen while the caller has the frame
    assert len(list(frames)) == 2
    monkeypatch.undo()
    assert len(seen) == 3 and min(seen) > 0  # set aside while each frame was associated
    assert gc.get_freeze_count() == 0
    gc.freeze()  # a caller's own freeze is left as it is
    try:
        frozen = gc.get_freeze_count()
        list(per_frame(scene.detections))
        assert gc.get_freeze_count() > 0.9 * frozen  # not unfrozen (a few frozen objects may be freed)
    finally:
        gc.unfreeze()


# ----- the path of a frame, read as calls ------------------------------------------------------

#: Shared by every step: the compiled kernels, the bottom layer, the deprecation shims.
SHARED = ("skeletrack._kernels", "skeletrack.costs", "skeletrack.camera", "skeletrack.skeleton",
          "skeletrack.structures", "skeletrack._compat")
#: The stage modules of a frame, in the pipeline's order (docs/README.md, "How a frame flows").
FRAME_STAGES = ("skeletrack.guidance", "skeletrack.correction", "skeletrack.association", "skeletrack.triangulation")


def _module_of(code, package_dir):
    """The skeletrack module a code object belongs to (by its file; None for other code).

    Rooted at the package's own folder, so that an installed copy (whose parent folder is
    site-packages, beside numpy and networkx) counts only skeletrack's files."""
    import pathlib

    try:
        rel = pathlib.Path(code.co_filename).resolve().relative_to(package_dir)
    except ValueError:
        return None
    parts = ["skeletrack", *rel.with_suffix("").parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _frame_paths(run):
    """Run ``run()`` and, for every call of reconstruct_frame in it, the skeletrack modules its
    calls enter, in order (a module entered from itself, or from shared code, is not counted)."""
    import pathlib
    import sys

    import skeletrack

    package_dir = pathlib.Path(skeletrack.__file__).resolve().parent
    paths, current = [], None
    depth = 0

    def shared(mod):
        return mod is None or mod.startswith(SHARED)

    def profile(frame, event, arg):
        nonlocal current, depth
        if event not in ("call", "return"):
            return
        mod = _module_of(frame.f_code, package_dir)
        if frame.f_code.co_name == "reconstruct_frame" and mod == "skeletrack.frame":
            if event == "call":
                current, depth = [], 0
            else:
                paths.append(current)
                current = None
            return
        if current is None or event != "call" or shared(mod):
            return
        caller = _module_of(frame.f_back.f_code, package_dir) if frame.f_back else None
        if mod != caller and mod != "skeletrack.frame":
            current.append(mod)

    sys.setprofile(profile)
    try:
        run()
    finally:
        sys.setprofile(None)
    return paths


def test_a_frame_enters_each_stage_once_in_the_pipelines_order():
    """Issue 14, criterion 4: from reconstruct, a guided frame's calls enter guidance, correction,
    association and triangulation once each, in that order, and never return to one they left
    (the kernels and the bottom layer aside)."""
    from skeletrack.config import Config, update_config
    from skeletrack.pipeline import reconstruct
    from skeletrack.synthetic import make_scene

    scene = make_scene("lab", seed=0, frames=4)
    config = update_config(Config(), refinement={"enabled": False})
    paths = _frame_paths(lambda: reconstruct(scene.detections, config))
    assert len(paths) == 4
    for path in paths[1:]:  # guided frames (the first has no tracks yet)
        entered = [m for i, m in enumerate(path) if i == 0 or m != path[i - 1]]
        assert entered == list(FRAME_STAGES), f"a frame's calls entered {entered}"
