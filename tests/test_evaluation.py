"""Metrics and the closed loop (policy/baselines -> two-stage CLIK -> robot FK) on a real G1 model."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_hube.evaluation.metrics import bone_size_stability, mpjoe, mpjpe, pose_metrics
from lerobot_hube.evaluation.report import format_table, summarise
from lerobot_hube.evaluation.rollout import (
    goal_only_ik,
    hold_pose,
    pelvis_local,
    reference_oracle,
    run_closed_loop,
)
from lerobot_hube.robots.clik import smooth_joint_trajectory
from lerobot_hube.robots.model import load_robot
from lerobot_hube.skeleton import KEYPOINTS, PoseError, pose_transform, quat_from_axis_angle


def _identity_poses(n: int = 1) -> np.ndarray:
    poses = np.zeros((n, 11, 7))
    poses[..., 6] = 1.0
    return poses


def test_mpjpe_and_mpjoe_on_known_offsets():
    target = _identity_poses(4)
    pred = target.copy()
    pred[:, KEYPOINTS.index("l_hand"), 0] += 0.03  # 3 cm on one end-effector
    pred[:, KEYPOINTS.index("l_elbow"), 3:] = quat_from_axis_angle(np.array([0, 0, 1.0]), 0.2)
    assert mpjpe(pred, target, "E-A") == pytest.approx(0.03 / 3)
    assert mpjpe(pred, target, "H-S") == pytest.approx(0.03 / 11)
    assert mpjoe(pred, target, "E-A") == pytest.approx(0.0, abs=1e-12)
    assert mpjoe(pred, target, "H-S") == pytest.approx(0.2 / 11)
    assert set(pose_metrics(pred, target)) == {"MPJPE E-A", "MPJPE H-S", "MPJOE E-A", "MPJOE H-S"}
    # q and -q are the same rotation
    flipped = target.copy()
    flipped[..., 3:] *= -1
    assert mpjoe(flipped, target) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(PoseError, match="non-finite"):
        bad = pred.copy()
        bad[0, 0, 0] = np.nan
        mpjpe(bad, target)


def test_bone_size_stability_is_zero_on_the_body_itself():
    g1 = load_robot("g1")
    body = g1.body_parameters()
    rest = body.rest_keypoints[None]
    assert bone_size_stability(rest, body.bone_lengths) == pytest.approx({"fixed": 0.0, "floating": 0.0}, abs=1e-9)
    stretched = rest.copy()
    elbow, wrist, hand = (KEYPOINTS.index(k) for k in ("l_elbow", "l_wrist", "l_hand"))
    forearm = rest[0, wrist, :3] - rest[0, elbow, :3]
    for kp in (wrist, hand):  # forearm 5 cm longer along its own direction
        stretched[..., kp, :3] += 0.05 * forearm / np.linalg.norm(forearm)
    out = bone_size_stability(stretched, body.bone_lengths)
    # one of the five fixed bones (neck->head, upper arms, forearms) is off by 5 cm
    assert out["fixed"] == pytest.approx(0.05 / 5) and out["floating"] == pytest.approx(0.0, abs=1e-9)


def test_pelvis_local_removes_any_rigid_motion_of_the_clip():
    g1 = load_robot("g1")
    qs = smooth_joint_trajectory(g1, 20, np.random.default_rng(0))
    clip = g1.keypoint_trajectory(qs)
    moving = np.stack([
        pose_transform(np.concatenate([[0.1 * t, -0.05 * t, 0.02 * t], Rotation.from_euler("z", 0.1 * t).as_quat()]), clip[t])
        for t in range(len(clip))
    ])  # fmt: skip
    local = pelvis_local(moving)
    np.testing.assert_allclose(local[..., :3], clip[..., :3], atol=1e-9)
    assert mpjoe(local, clip) < 1e-6


@pytest.fixture(scope="module")
def g1_reference():
    g1 = load_robot("g1")
    qs = smooth_joint_trajectory(g1, 60, np.random.default_rng(7))
    return g1.keypoint_trajectory(qs)


def test_closed_loop_baselines_on_a_feasible_reference(g1_reference):
    """A reference the robot can reach exactly: the ground-truth row tracks it to CLIK accuracy, holding
    still does not, and the goal-only IK reaches the end-effectors better than holding still."""
    g1 = load_robot("g1")
    k = 3
    runs = {
        "ground_truth": run_closed_loop(reference_oracle(g1_reference, k), g1, g1_reference, "wave", lookahead=k),
        "hold": run_closed_loop(hold_pose, g1, g1_reference, "wave", lookahead=k),
        "goal_ik": run_closed_loop(goal_only_ik, g1, g1_reference, "wave", lookahead=k),
    }
    for r in runs.values():
        assert r.executed.shape == (len(g1_reference) - k, 11, 7)
        assert r.joints.shape == (len(g1_reference) - k + 1, g1.nq)
        assert np.all(r.joints >= g1.lower - 1e-12) and np.all(r.joints <= g1.upper + 1e-12)
        np.testing.assert_allclose(r.reference, g1_reference[k:])
    gt = pose_metrics(runs["ground_truth"].executed, runs["ground_truth"].reference)
    hold = pose_metrics(runs["hold"].executed, runs["hold"].reference)
    ik = pose_metrics(runs["goal_ik"].executed, runs["goal_ik"].reference)
    assert gt["MPJPE H-S"] < 1e-3 and gt["MPJOE H-S"] < 1e-2
    assert hold["MPJPE H-S"] > 10 * gt["MPJPE H-S"]
    assert ik["MPJPE E-A"] < hold["MPJPE E-A"]
    # holding still never moves the robot after the start pose
    np.testing.assert_allclose(runs["hold"].joints[1:], runs["hold"].joints[:-1], atol=1e-6)
    table = format_table({m: summarise([r], g1.body_parameters().bone_lengths) for m, r in runs.items()})
    assert "ground truth" in table and "hold the current pose" in table


def test_closed_loop_rejects_bad_proposals(g1_reference):
    def nan_proposer(state, goal, task):
        out = state.copy()
        out[3, 0] = np.nan
        return out

    with pytest.raises(PoseError, match="non-finite"):
        run_closed_loop(nan_proposer, "g1", g1_reference[:6], "wave", lookahead=1)
    with pytest.raises(ValueError, match="lookahead"):
        run_closed_loop(hold_pose, "g1", g1_reference[:3], "wave", lookahead=3)


def test_policy_in_the_closed_loop_matches_predict_poses(g1_reference):
    """The runner's per-step fast path (embedding cached per sentence, network called directly) gives
    what the public ``predict_poses`` gives, and a HuBE policy drives G1 through the loop."""
    import torch

    import lerobot_policy_hube  # noqa: F401
    from lerobot_hube.evaluation.rollout import policy_proposer
    from lerobot_hube.policies.hube import HubeConfig, HubePolicy
    from lerobot_hube.skeleton import END_EFFECTOR_INDICES

    torch.manual_seed(0)
    policy = HubePolicy(HubeConfig(device="cpu")).eval()
    torch.nn.init.normal_(policy.model.head.weight, std=0.05)  # make the network's output matter
    task = "You wave at a friend across the street."
    state, goal = g1_reference[0], g1_reference[3][list(END_EFFECTOR_INDICES)]
    fast = policy_proposer(policy)(state, goal, task)
    slow = policy.predict_poses(state[None], goal[None], [task])[0]
    np.testing.assert_allclose(fast, slow, atol=1e-5)
    assert np.abs(fast - state).max() > 1e-3  # the network moved something

    g1 = load_robot("g1")
    run = run_closed_loop(policy_proposer(policy), g1, g1_reference[:8], task, lookahead=1, method="hube")
    assert run.executed.shape == (7, 11, 7)
    assert np.all(run.joints >= g1.lower - 1e-12) and np.all(run.joints <= g1.upper + 1e-12)
    np.testing.assert_allclose(np.linalg.norm(run.proposed[..., 3:], axis=-1), 1.0, atol=1e-5)
