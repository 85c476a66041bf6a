"""Robot specs, Pinocchio models and body parameters, on the real installed robot models (no mocks)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from lerobot_hube.cli import main as hube_main
from lerobot_hube.robots.model import RobotModel, body_parameters, load_robot
from lerobot_hube.robots.spec import (
    CAPABILITIES,
    GROUPS,
    RobotAssetMissingError,
    RobotSpecError,
    UnknownRobotError,
    _parse,
    load_spec,
    robot_names,
)
from lerobot_hube.skeleton import BONES, IDENTITY_QUAT, KEYPOINT_INDEX, BoneType, quat_angle

MAIN_ROBOTS = ("g1", "h1", "talos", "gr1t2")
ALL_ROBOTS = tuple(robot_names())
K = KEYPOINT_INDEX


def test_at_least_nine_humanoids_and_the_main_four():
    assert len(ALL_ROBOTS) >= 9
    for name in MAIN_ROBOTS:
        assert set(load_spec(name).supports) == set(CAPABILITIES), f"{name} must support everything"


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_rest_keypoint_orientations_are_identity(name):
    rest = load_robot(name).keypoint_poses(load_robot(name).q_rest)
    # |xyz| of a unit quaternion is sin(angle / 2): well conditioned near the identity, where
    # 2 acos(w) cannot resolve angles below ~3e-8 rad in float64.
    angles = 2.0 * np.arcsin(np.minimum(np.linalg.norm(rest[:, 3:6], axis=1), 1.0))
    assert np.all(angles < 1e-9), dict(zip(K, angles, strict=True))
    assert np.allclose(quat_angle(rest[:, 3:], IDENTITY_QUAT), 0.0, atol=1e-7)
    assert np.allclose(rest[K["pelvis"], :3], 0.0)


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_rest_layout_is_anatomical(name):
    """Upright, facing +x, arms hanging at the sides: checked on positions from FK."""
    p = load_robot(name).keypoint_poses(load_robot(name).q_rest)[:, :3]
    assert p[K["head"], 2] > p[K["neck"], 2] > p[K["pelvis"], 2]
    for side, sign in (("l", 1.0), ("r", -1.0)):
        shoulder, elbow, wrist, hand = (p[K[f"{side}_{j}"]] for j in ("shoulder", "elbow", "wrist", "hand"))
        assert sign * shoulder[1] > 0.05 and sign * hand[1] > 0.05, f"{side} arm on the wrong side"
        assert hand[2] < elbow[2] < shoulder[2], "arms must hang below the shoulders"
        np.testing.assert_allclose(hand, wrist, atol=1e-12)  # *_hand shares the wrist's position
        upper, fore = elbow - shoulder, wrist - elbow
        # Hanging: each segment within 20 degrees of straight down.
        for seg in (upper, fore):
            assert -seg[2] / np.linalg.norm(seg) > np.cos(np.radians(20)), f"{side} arm is not hanging: {seg}"
    # Left/right mirror images (within 3 cm: some URDFs are not exactly symmetric).
    mirror = np.array([1.0, -1.0, 1.0])
    for j in ("shoulder", "elbow", "wrist"):
        np.testing.assert_allclose(p[K[f"l_{j}"]], p[K[f"r_{j}"]] * mirror, atol=0.03)


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_elbow_flexes_forward(name):
    """The rest pose's upper-arm twist is anatomical: bending the elbow swings the hand forward (+x)."""
    robot = load_robot(name)
    m = robot.model
    for side in ("l", "r"):
        elbow_joint = m.names[m.frames[robot.position_frame_ids[K[f"{side}_elbow"]]].parentJoint]
        i = robot.joint_index(elbow_joint)
        rest = robot.q_rest[i]
        room_up, room_down = robot.upper[i] - rest, rest - robot.lower[i]
        q = robot.q_rest.copy()
        q[i] = rest + min(1.2, room_up) if room_up > room_down else rest - min(1.2, room_down)
        before = robot.keypoint_poses(robot.q_rest)[K[f"{side}_wrist"], :3]
        after = robot.keypoint_poses(q)[K[f"{side}_wrist"], :3]
        assert after[0] - before[0] > 0.05, (
            f"{name}: flexing {elbow_joint} moves the wrist by {after - before}"
        )
        assert abs(after[1] - before[1]) < 0.5 * (after[0] - before[0]), (
            f"{name}: {elbow_joint} bends sideways"
        )


# Plausible adult-to-child humanoid proportions (m); FIELD_NOTES gives G1 0.18/0.18/0.28 .. H1 0.33/0.27/0.43.
PLAUSIBLE = {
    "pelvis->neck": (0.15, 0.8),
    "neck->head": (0.05, 0.3),
    "neck->l_shoulder": (0.05, 0.35),
    "l_shoulder->l_elbow": (0.12, 0.4),
    "l_elbow->l_wrist": (0.1, 0.35),
}


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_every_robot_gives_plausible_body_parameters(name):
    body = body_parameters(name)
    assert list(body.bone_lengths) == [b.name for b in BONES]
    for b in BONES:
        length = body.bone_lengths[b.name]
        assert body.bone_types[b.name] == b.type
        if b.type == BoneType.ZERO:
            assert length == pytest.approx(0.0, abs=1e-12)
            continue
        key = b.name.replace("r_", "l_")
        lo, hi = PLAUSIBLE[key]
        assert lo < length < hi, f"{name}: {b.name} = {length:.3f} m outside [{lo}, {hi}]"
        mirrored = body.bone_lengths[b.name.replace("l_", "r_")] if "l_" in b.name else length
        assert abs(mirrored - length) < 0.01, f"{name}: {b.name} left/right differ"
    d = body.as_dict()
    assert len(d["bones"]) == len(BONES) and set(d["rest_keypoints"]) == set(K)


def test_main_robot_bone_lengths_match_field_notes():
    """Rough rest bone lengths FIELD_NOTES measured (upper arm, forearm, shoulder width), within 5 cm."""
    expected = {"h1": (0.33, 0.27, 0.43), "talos": (0.27, 0.27, 0.59), "gr1t2": (0.25, 0.25, 0.38)}
    for name, (upper, fore, width) in expected.items():
        p = load_robot(name).keypoint_poses(load_robot(name).q_rest)[:, :3]
        got = (
            np.linalg.norm(p[K["l_elbow"]] - p[K["l_shoulder"]]),
            np.linalg.norm(p[K["l_wrist"]] - p[K["l_elbow"]]),
            np.linalg.norm(p[K["l_shoulder"]] - p[K["r_shoulder"]]),
        )
        np.testing.assert_allclose(got, (upper, fore, width), atol=0.05, err_msg=name)


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_groups_and_rest_fit_the_model(name):
    robot = load_robot(name)
    seen: set[str] = set()
    for g in GROUPS:
        joints = robot.spec.groups[g]
        assert joints or g == "torso", f"{name}: empty {g} group"
        assert not seen & set(joints), f"{name}: a joint is in two groups"
        seen |= set(joints)
        idx = robot.group_indices(g)
        assert [robot.joint_names[i] for i in idx] == list(joints)  # 1-dof joints: q index == joint order
    assert np.all(robot.q_rest >= robot.lower - 1e-9) and np.all(robot.q_rest <= robot.upper + 1e-9)
    assert len(robot.position_frame_ids) == len(robot.rotation_frame_ids) == len(K)


def test_aliases_and_case():
    assert load_robot("gr1") is load_robot("gr1t2")
    assert load_robot("G1") is load_robot("g1")


def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(UnknownRobotError) as err:
        load_robot("asimo")
    message = str(err.value)
    assert "asimo" in message and all(n in message for n in ALL_ROBOTS)


def test_missing_asset_distribution_names_the_package():
    spec = load_spec("g1")
    missing = dataclasses.replace(
        spec, asset=dataclasses.replace(spec.asset, distribution="hube-no-such-robot-models")
    )
    with pytest.raises(RobotAssetMissingError, match="hube-no-such-robot-models") as err:
        RobotModel(missing)
    assert "install" in str(err.value)


def test_icub_base_rotation_turns_its_backward_root():
    """iCub's root link has x backward, y right: the spec's base_rpy turns it to the anatomical frame."""
    robot = load_robot("icub")
    assert robot.spec.base_rpy[2] == pytest.approx(np.pi)
    p = robot.keypoint_poses(robot.q_rest)[:, :3]
    assert p[K["l_hand"], 1] > 0  # in root coordinates the left arm is at -y


def test_bad_spec_file_is_a_clear_error(tmp_path):
    text = load_spec("g1").path.read_text()
    bad = tmp_path / "g1.toml"
    bad.write_text(text.replace("[keypoints.head]", "[keypoints.nose]"))
    with pytest.raises(RobotSpecError, match="missing \\['head'\\]"):
        _parse(bad)
    wrong_frame = tmp_path / "g1b.toml"
    wrong_frame.write_text(
        text.replace('name = "g1"', 'name = "g1b"').replace('frame = "pelvis"', 'frame = "no_such_link"')
    )
    with pytest.raises(RobotSpecError, match="no_such_link"):
        RobotModel(_parse(wrong_frame))


# -- CLI ------------------------------------------------------------------------------------------


def test_cli_list_json(capsys):
    assert hube_main(["robots", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(ALL_ROBOTS)
    by_name = {r["name"]: r for r in rows}
    assert (
        by_name["g1"]["dof"] == 29
        and by_name["h1"]["dof"] == 19
        and by_name["talos"]["package"] == "example-robot-data"
    )
    assert by_name["gr1t2"]["aliases"] == ["gr1"]
    for r in rows:
        assert r["installed"] and r["dof"] > 0 and r["licence"] and "body" in r["supports"]


def test_cli_show_json_and_text(capsys):
    assert hube_main(["robots", "show", "talos", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["name"] == "talos" and out["dof"] == 32
    assert {b["bone"]: b["type"] for b in out["bones"]} == {b.name: str(b.type) for b in BONES}
    assert all(b["length_m"] >= 0 for b in out["bones"])
    assert hube_main(["robots", "show", "h1"]) == 0
    text = capsys.readouterr().out
    assert "l_shoulder->l_elbow" in text and "fixed" in text and "floating" in text


def test_cli_unknown_robot_is_one_line_exit_2(capsys):
    assert hube_main(["robots", "show", "asimo"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "unknown robot 'asimo'" in lines[0] and "g1" in lines[0]


def test_cli_list_is_fast_to_import():
    """`hube robots list` must not import torch or MuJoCo (it is the command people run first)."""
    code = (
        "import sys, io, contextlib\n"
        "from lerobot_hube.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert main(['robots', 'list', '--json']) == 0\n"
        "print(sorted(m for m in ('torch', 'mujoco', 'lerobot') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_keypoint_poses_equal_pinocchio_frame_placements(name):
    """The one-matmul keypoint FK against Pinocchio's own frame placements of the keypoint frames, on
    random configurations (large rotations included: every quaternion branch is exercised)."""
    import pinocchio as pin

    from lerobot_hube.skeleton import quat_to_matrix

    robot = load_robot(name)
    data = robot.model.createData()
    rng = np.random.default_rng(1)
    lo, hi = np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi)
    rb = robot.base_rotation
    for _ in range(20):
        q = rng.uniform(lo, hi)
        poses = robot.keypoint_poses(q)
        pin.framesForwardKinematics(robot.model, data, q)
        for i, (pid, rid) in enumerate(zip(robot.position_frame_ids, robot.rotation_frame_ids, strict=True)):
            np.testing.assert_allclose(poses[i, :3], rb.T @ (data.oMf[pid].translation - robot.pelvis_position), atol=1e-12)
            np.testing.assert_allclose(quat_to_matrix(poses[i, 3:]), rb.T @ data.oMf[rid].rotation, atol=1e-9)
        assert np.all(poses[:, 6] >= 0.0)
        np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-12)
