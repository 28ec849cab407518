import numpy as np
import pytest

from skeletrack.skeleton import SKELETONS, HeadModel, Skeleton, convert, get_skeleton, guess_skeleton, to_shelf14


def test_layouts_are_consistent():
    for sk in SKELETONS.values():
        assert len(set(sk.joints)) == sk.num_joints
        flip = sk.flip_index
        assert np.all(flip[flip] == np.arange(sk.num_joints))  # an involution
        lengths = sk.nominal_bone_lengths_m
        assert np.all(np.isfinite(lengths)) and np.all(lengths > 0.02)
    assert get_skeleton("BODY_25").name == "body25" and get_skeleton("coco").name == "coco17"
    assert get_skeleton("body25b").index("HeadTop") == 18
    assert set(get_skeleton("body25").limb_pairs) == {"arms", "legs"}


def test_unknown_names_are_clear_errors():
    with pytest.raises(ValueError, match="unknown skeleton 'body26'"):
        get_skeleton("body26")
    with pytest.raises(ValueError, match="18 keypoints"):
        guess_skeleton(18)
    with pytest.raises(KeyError, match="did you mean"):
        get_skeleton("body25").index("LWrst")
    assert guess_skeleton(25).name == "body25" and guess_skeleton(133).name == "coco133"


def test_convert_by_name_and_derived_joints():
    coco = get_skeleton("coco17").reference_pose()
    b25 = convert(coco, "coco17", "body25")
    sk = get_skeleton("body25")
    np.testing.assert_allclose(b25[sk.index("LWrist")], coco[get_skeleton("coco17").index("LWrist")])
    mid = (coco[11] + coco[12]) / 2  # MidHip from the hips
    np.testing.assert_allclose(b25[sk.index("MidHip")], mid)
    assert np.all(np.isnan(b25[sk.index("LBigToe")]))  # COCO has no feet


def test_shelf_head_models():
    body = get_skeleton("body25").reference_pose()  # facing +x, z up
    facing = to_shelf14(body, "body25")
    bottom, top = facing[12], facing[13]
    ears = (body[17] + body[18]) / 2
    shoulders = (body[2] + body[5]) / 2
    np.testing.assert_allclose(bottom, (ears + shoulders) / 2)
    np.testing.assert_allclose(top - bottom, [0.125, 0.0, 0.145], atol=1e-12)  # forward is +x
    axis = to_shelf14(body, "body25", HeadModel(style="axis", top_up_m=0.12))
    u = (ears - shoulders) / np.linalg.norm(ears - shoulders)
    np.testing.assert_allclose(axis[13], ears + 0.12 * u)
    # The facing model turns with the person.
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    turned = body @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T
    t14 = to_shelf14(turned, "body25")
    np.testing.assert_allclose(t14[13] - t14[12], [0.0, 0.125, 0.145], atol=1e-12)
    # Without a nose, the shoulders give the facing direction.
    no_nose = body.copy()
    no_nose[0] = np.nan
    np.testing.assert_allclose(to_shelf14(no_nose, "body25")[13] - to_shelf14(no_nose, "body25")[12],
                               [0.125, 0.0, 0.145], atol=1e-12)
    with pytest.raises(ValueError, match="style"):
        HeadModel(style="nope")


def test_layouts_with_a_head_top_use_it():
    halpe = get_skeleton("halpe26").reference_pose()
    s = to_shelf14(halpe, "halpe26")
    np.testing.assert_allclose(s[13], halpe[get_skeleton("halpe26").index("HeadTop")])


def test_a_skeleton_built_from_lists_is_hashable_and_triangulates():
    """Stage caches are keyed on the skeleton: one made from lists must work like the built-in."""
    from skeletrack.triangulation import implausible_bones

    sk = get_skeleton("body25")
    mine = Skeleton("mine", list(sk.joints), [list(b) for b in sk.bones])
    assert isinstance(mine.joints, tuple) and isinstance(mine.bones[0], tuple) and hash(mine)
    assert not implausible_bones(sk.reference_pose()[None], mine)[0]
