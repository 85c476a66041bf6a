"""MuJoCo scenes built from the robots' URDFs, agreement with Pinocchio, and offscreen rendering (EGL)."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest

from lerobot_hube.cli import main as hube_main
from lerobot_hube.robots.model import load_robot
from lerobot_hube.robots.mujoco_scene import RobotScene, build_scene, mujoco
from lerobot_hube.robots.render import Renderer, render_frames, save_mp4, save_png
from lerobot_hube.robots.spec import RobotUsageError, load_spec, robot_names
from lerobot_hube.skeleton import KEYPOINT_INDEX, quat_angle

MAIN_ROBOTS = ("g1", "h1", "talos", "gr1t2")
MUJOCO_ROBOTS = tuple(n for n in robot_names() if "mujoco" in load_spec(n).supports)
RENDER_ROBOTS = tuple(n for n in robot_names() if "render" in load_spec(n).supports)
K = KEYPOINT_INDEX


@cache
def scene(name: str) -> RobotScene:
    return build_scene(name)


def random_configs(name: str, n: int, seed: int) -> np.ndarray:
    robot = load_robot(name)
    lo, hi = np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, robot.nq))


@pytest.mark.parametrize("name", MAIN_ROBOTS)
def test_pinocchio_and_mujoco_agree_on_random_configs(name):
    s, robot = scene(name), load_robot(name)
    worst_pos, worst_rot = 0.0, 0.0
    for q in random_configs(name, 50, seed=7):
        s.set_q(q)
        mj, pn = s.keypoint_poses(), robot.keypoint_poses(q)
        worst_pos = max(worst_pos, float(np.abs(mj[:, :3] - pn[:, :3]).max()))
        worst_rot = max(worst_rot, float(quat_angle(mj[:, 3:], pn[:, 3:]).max()))
    assert worst_pos < 1e-6, f"{name}: keypoint positions differ by {worst_pos:.2e} m"
    assert worst_rot < 1e-6, f"{name}: keypoint orientations differ by {worst_rot:.2e} rad"


@pytest.mark.parametrize("name", MUJOCO_ROBOTS)
def test_every_scene_builds_stands_and_agrees(name):
    s, robot = scene(name), load_robot(name)
    s.set_q(robot.q_rest)
    # Standing: the lowest robot geometry touches the floor, the robot faces +x (left hand at +y).
    lo = min(
        float(
            s.data.geom_xpos[g][2]
            - (0 if s.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH else s.model.geom_rbound[g])
        )
        for g in range(s.model.ngeom)
        if s.model.geom_bodyid[g] != 0
    )
    assert lo > -0.05 and s.height > 0.8, (
        f"{name}: not standing on the floor (lowest {lo:.3f} m, height {s.height:.2f})"
    )
    world = s.pelvis_to_world(s.keypoint_poses()[:, :3])
    assert world[K["l_hand"], 1] > 0 > world[K["r_hand"], 1]
    assert world[K["head"], 2] > world[K["pelvis"], 2] > 0
    q = random_configs(name, 1, seed=3)[0]
    s.set_q(q)
    np.testing.assert_allclose(s.keypoint_poses()[:, :3], robot.keypoint_poses(q)[:, :3], atol=1e-6)


@pytest.mark.parametrize("name", ("talos", "gr1t2"))
def test_joints_cross_by_name_not_index(name):
    """MuJoCo orders these robots' joints differently from Pinocchio; values must land on the right joint."""
    s, robot = scene(name), load_robot(name)
    assert not np.array_equal(s.qpos_index, np.arange(robot.nq)), "expected a different joint order"
    moved = [j for j in robot.spec.actuated_joints if s.model.joint(j).qposadr[0] != robot.joint_index(j)]
    assert moved, "no joint whose MuJoCo address differs from its Pinocchio index"
    joint = moved[0]
    i = robot.joint_index(joint)
    target = 0.3 * robot.lower[i] + 0.7 * robot.upper[i]
    s.set_joint_values({joint: target})
    assert s.data.qpos[s.model.joint(joint).qposadr[0]] == pytest.approx(target)
    # The MuJoCo joint that sits at address i (Pinocchio's index of `joint`) is another joint, left at rest.
    other = s.model.joint(int(np.flatnonzero(s.model.jnt_qposadr == i)[0])).name
    assert other != joint
    assert s.data.qpos[i] == pytest.approx(robot.q_rest[robot.joint_index(other)])
    with pytest.raises(RobotUsageError, match="shape"):
        s.set_q(np.zeros(robot.nq + 1))


def robot_pixel_share(renderer: Renderer, q=None) -> float:
    """Share of the image covered by robot geometry (segmentation render: objects on non-world bodies)."""
    r = renderer._renderer
    r.enable_segmentation_rendering()
    try:
        renderer.render(q)
        seg = r.render()
    finally:
        r.disable_segmentation_rendering()
    ids, types = seg[..., 0], seg[..., 1]
    model = renderer.scene.model
    geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
    robot = np.zeros_like(geom)
    robot[geom] = model.geom_bodyid[ids[geom]] != 0
    return float(robot.mean())


@pytest.mark.parametrize("name", MAIN_ROBOTS)
def test_rendered_png_is_non_trivial(name, tmp_path):
    with Renderer(scene(name), size=(240, 240)) as r:
        frame = r.render()
        share = robot_pixel_share(r)
    assert frame.shape == (240, 240, 3) and frame.dtype == np.uint8
    assert 0.03 < share < 0.6, f"{name}: robot covers {share:.1%} of the image"
    assert 20 < frame.mean() < 235 and frame.std() > 15, "blank, black or saturated frame"
    path = save_png(tmp_path / f"{name}.png", frame)
    import imageio.v3 as iio

    np.testing.assert_array_equal(iio.imread(path), frame)


@pytest.mark.parametrize("name", tuple(n for n in RENDER_ROBOTS if n not in MAIN_ROBOTS))
def test_other_robots_render(name):
    with Renderer(scene(name), size=(128, 128)) as r:
        share = robot_pixel_share(r)
    assert 0.01 < share < 0.6, f"{name}: robot covers {share:.1%} of the image"
    if any(p.lower().endswith(".dae") for p in scene(name).dropped_meshes):
        assert scene(name).dropped_meshes  # shown as sticks, and said so


def test_trajectory_frames_markers_and_mp4(tmp_path):
    robot = load_robot("g1")
    qs = np.repeat(robot.q_rest[None], 6, axis=0)
    shoulder = robot.joint_index("left_shoulder_pitch_joint")
    qs[:, shoulder] = np.linspace(0.0, -1.2, 6)  # raise the left arm forward
    markers = np.repeat(robot.keypoint_poses(robot.q_rest)[None, :, :3], 6, axis=0) + np.array([0.0, -0.7, 0.0])
    frames = render_frames(scene("g1"), qs, size=(160, 120))
    with_markers = render_frames(scene("g1"), qs, size=(160, 120), markers=markers)
    assert len(frames) == 6 and frames[0].shape == (120, 160, 3)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.2, "the arm motion must show"
    assert np.abs(with_markers[0].astype(int) - frames[0].astype(int)).mean() > 0.2, "markers must show"
    path = save_mp4(tmp_path / "g1.mp4", with_markers, fps=10)
    import imageio.v3 as iio

    video = iio.imread(path)
    assert video.shape == (6, 120, 160, 3)
    with pytest.raises(RobotUsageError, match="markers"):
        render_frames(scene("g1"), qs, size=(64, 64), markers=markers[:2])


def test_cli_render_json(tmp_path, capsys):
    out = tmp_path / "talos.png"
    assert hube_main(["robots", "render", "talos", "--out", str(out), "--size", "200x160", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["robot"] == "talos" and info["size"] == [200, 160] and out.is_file()
    import imageio.v3 as iio

    assert iio.imread(out).shape == (160, 200, 3)
    assert hube_main(["robots", "render", "talos", "--out", str(tmp_path / "x.jpg")]) == 2
    assert "png" in capsys.readouterr().err
