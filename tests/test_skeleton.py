"""The skeleton contract (DESIGN.md) and quaternion helpers, checked against scipy."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from lerobot_hube import skeleton as sk


def test_keypoint_and_bone_contract():
    assert sk.KEYPOINTS == (
        "pelvis", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "l_hand",
        "r_shoulder", "r_elbow", "r_wrist", "r_hand",
    )  # fmt: skip
    assert sk.END_EFFECTORS == ("head", "l_hand", "r_hand")
    assert sk.STATE_DIM == 77 and sk.GOAL_DIM == 21
    types = {b.name: b.type for b in sk.BONES}
    assert types["pelvis->neck"] is sk.BoneType.FLOATING
    assert types["neck->l_shoulder"] is sk.BoneType.FLOATING
    assert types["neck->head"] is sk.BoneType.FIXED
    assert types["l_elbow->l_wrist"] is sk.BoneType.FIXED
    assert types["r_wrist->r_hand"] is sk.BoneType.ZERO
    # parents come before children, so a walk in BONES order reaches every keypoint from the pelvis
    seen = {"pelvis"}
    for b in sk.BONES:
        assert b.parent in seen
        seen.add(b.child)
    assert seen == set(sk.KEYPOINTS)
    assert sk.state_feature_names()[:8] == ["pelvis.x", "pelvis.y", "pelvis.z", "pelvis.qx", "pelvis.qy", "pelvis.qz", "pelvis.qw", "neck.x"]
    assert len(sk.goal_feature_names()) == 21


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(0)
    a = Rotation.random(64, random_state=1)
    b = Rotation.random(64, random_state=2)
    qa, qb = a.as_quat(), b.as_quat()  # scipy is xyzw, like us
    np.testing.assert_allclose(sk.quat_canonical(sk.quat_multiply(qa, qb)), sk.quat_canonical((a * b).as_quat()), atol=1e-12)
    v = rng.normal(size=(64, 3))
    np.testing.assert_allclose(sk.quat_rotate(qa, v), a.apply(v), atol=1e-12)
    np.testing.assert_allclose(sk.quat_to_matrix(qa), a.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(sk.matrix_to_quat(a.as_matrix()), sk.quat_canonical(qa), atol=1e-12)
    np.testing.assert_allclose(sk.quat_angle(qa, qb), (a.inv() * b).magnitude(), atol=1e-9)
    t = 0.3
    expect = np.stack([Slerp([0, 1], Rotation.from_quat([qa[i], qb[i]]))(t).as_quat() for i in range(64)])
    np.testing.assert_allclose(sk.quat_canonical(sk.quat_slerp(qa, qb, t)), sk.quat_canonical(expect), atol=1e-9)
    np.testing.assert_allclose(sk.wxyz_to_xyzw(sk.xyzw_to_wxyz(qa)), qa)


def test_matrix_to_quat_handles_every_branch():
    # 180-degree turns about each axis exercise the non-trace branches of Shepperd's method
    for axis in np.eye(3):
        m = Rotation.from_rotvec(np.pi * axis).as_matrix()
        np.testing.assert_allclose(sk.quat_to_matrix(sk.matrix_to_quat(m)), m, atol=1e-12)


def test_pose_transforms_round_trip():
    rng = np.random.default_rng(3)
    ref = np.concatenate([rng.normal(size=3), Rotation.random(random_state=4).as_quat()])
    poses = np.concatenate([rng.normal(size=(11, 3)), Rotation.random(11, random_state=5).as_quat()], axis=1)
    back = sk.pose_transform(ref, sk.pose_inverse_transform(ref, poses))
    np.testing.assert_allclose(back[:, :3], poses[:, :3], atol=1e-12)
    np.testing.assert_allclose(sk.quat_angle(back[:, 3:], poses[:, 3:]), 0.0, atol=1e-6)


def test_validate_poses_errors_name_the_problem():
    good = np.tile([0, 0, 0, 0, 0, 0, 1.0], (11, 1))
    assert sk.validate_poses(good.reshape(77)).shape == (11, 7)
    with pytest.raises(sk.PoseError, match="expected shape"):
        sk.validate_poses(np.zeros((10, 7)))
    bad = good.copy()
    bad[4, 1] = np.nan
    with pytest.raises(sk.PoseError, match="non-finite"):
        sk.validate_poses(bad)
    bad = good.copy()
    bad[2, 3:] = [0, 0, 0, 2.0]
    with pytest.raises(sk.PoseError, match="unit length"):
        sk.validate_poses(bad)
