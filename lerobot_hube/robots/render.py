"""Offscreen rendering of robot poses and joint trajectories (MuJoCo, ``MUJOCO_GL=egl``), to PNG and MP4.

Typical use (the evaluation room renders a robot rollout with the human clip beside it)::

    from lerobot_hube.robots.render import Renderer, save_mp4

    with Renderer("g1", size=(480, 480)) as r:          # builds the scene once
        frames = r.render_trajectory(qs)                 # qs (T, nq) in RobotModel.joint_names order
        # or with HPose keypoints drawn as a stick figure, e.g. the human clip 0.8 m to the robot's right:
        frames = r.render_trajectory(qs, markers=human_poses[..., :3] + [0.0, -0.8, 0.0])
    save_mp4("rollout.mp4", frames, fps=30)

``markers`` are positions in the robot's *pelvis frame* (HPose coordinates: x forward, y left, z up,
origin at the robot's pelvis keypoint): an (T, 11, 3) array in :data:`~lerobot_hube.skeleton.KEYPOINTS`
order is drawn with its bones; any other (T, K, 3) as dots. One-shot helpers: :func:`render_frames`,
:func:`render_pose`, :func:`save_png`, :func:`save_mp4`.

Speed on a 2-core CPU with Mesa llvmpipe: shadows and multisampling are off (FIELD_NOTES: with
shadows one frame costs ~10x more).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from lerobot_hube.robots.model import RobotModel
from lerobot_hube.robots.mujoco_scene import RobotScene, build_scene, mujoco
from lerobot_hube.robots.spec import RobotUsageError
from lerobot_hube.skeleton import BONE_INDEX_PAIRS, NUM_KEYPOINTS

DEFAULT_SIZE = (480, 480)  # (width, height) in pixels
MARKER_RGBA = (0.95, 0.35, 0.1, 1.0)


class Renderer:
    """Renders one robot's scene from its ``front`` camera (or a named/free camera).

    ``size`` is (width, height) in pixels. Build once, render many frames; close (or use ``with``)
    to free the GL context.
    """

    def __init__(
        self,
        robot: str | RobotModel | RobotScene,
        size: tuple[int, int] = DEFAULT_SIZE,
        camera: str = "front",
    ):
        self.scene = robot if isinstance(robot, RobotScene) else build_scene(robot)
        width, height = (int(size[0]), int(size[1]))
        if width < 16 or height < 16:
            raise RobotUsageError(f"image size must be at least 16x16 pixels, got {width}x{height}")
        model = self.scene.model
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.camera = camera
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    # -- frames ------------------------------------------------------------------------------------
    def render(
        self, q: np.ndarray | dict[str, float] | None = None, markers: np.ndarray | None = None
    ) -> np.ndarray:
        """One RGB frame (H, W, 3) uint8 of configuration ``q`` (array in RobotModel order, a dict of
        joint name -> rad over the rest pose, or ``None`` for the rest pose), with optional markers."""
        if q is None:
            self.scene.set_q(self.scene.robot.q_rest)
        elif isinstance(q, dict):
            self.scene.set_joint_values(q)
        else:
            self.scene.set_q(q)
        self._renderer.update_scene(self.scene.data, camera=self.camera)
        if markers is not None:
            self._add_markers(np.asarray(markers, dtype=np.float64))
        return self._renderer.render().copy()

    def render_trajectory(
        self, qs: np.ndarray | Sequence[dict[str, float]], markers: np.ndarray | None = None
    ) -> list[np.ndarray]:
        """Frames of a joint trajectory: ``qs`` (T, nq) in RobotModel.joint_names order (or T dicts);
        ``markers`` None or (T, K, 3) pelvis-frame points per frame."""
        qs_list = list(qs) if not isinstance(qs, np.ndarray) else list(np.atleast_2d(qs))
        if markers is not None:
            markers = np.asarray(markers, dtype=np.float64)
            if markers.ndim != 3 or markers.shape[0] != len(qs_list) or markers.shape[2] != 3:
                raise RobotUsageError(
                    f"markers must be (T={len(qs_list)}, K, 3) pelvis-frame positions, got {markers.shape}"
                )
        return [self.render(q, None if markers is None else markers[t]) for t, q in enumerate(qs_list)]

    def _add_markers(self, points: np.ndarray) -> None:
        if points.ndim != 2 or points.shape[1] != 3:
            raise RobotUsageError(f"markers of one frame must be (K, 3) positions, got {points.shape}")
        world = self.scene.pelvis_to_world(points)
        scn = self._renderer.scene
        radius = 0.018 * max(self.scene.height, 0.5)
        eye = np.eye(3).ravel()

        def next_geom():
            if scn.ngeom >= scn.maxgeom:
                return None
            scn.ngeom += 1
            return scn.geoms[scn.ngeom - 1]

        for p in world:
            g = next_geom()
            if g is None:
                return
            mujoco.mjv_initGeom(
                g,
                mujoco.mjtGeom.mjGEOM_SPHERE,
                np.array([radius, 0, 0]),
                p,
                eye,
                np.array(MARKER_RGBA, dtype=np.float32),
            )
        if len(world) == NUM_KEYPOINTS:
            for a, b in BONE_INDEX_PAIRS:
                if np.linalg.norm(world[a] - world[b]) < 1e-6:
                    continue  # wrist -> hand shares a position
                g = next_geom()
                if g is None:
                    return
                mujoco.mjv_initGeom(
                    g,
                    mujoco.mjtGeom.mjGEOM_CAPSULE,
                    np.zeros(3),
                    np.zeros(3),
                    eye,
                    np.array(MARKER_RGBA, dtype=np.float32),
                )
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.45 * radius, world[a], world[b])

    # -- lifetime ----------------------------------------------------------------------------------
    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_frames(
    robot: str | RobotModel | RobotScene,
    qs: np.ndarray | Sequence[dict[str, float]],
    size: tuple[int, int] = DEFAULT_SIZE,
    markers: np.ndarray | None = None,
    camera: str = "front",
) -> list[np.ndarray]:
    """RGB frames (H, W, 3) uint8 of joint trajectory ``qs`` (T, nq) or one configuration (nq,)."""
    with Renderer(robot, size=size, camera=camera) as r:
        return r.render_trajectory(qs, markers=markers)


def render_pose(
    robot: str | RobotModel | RobotScene,
    q: np.ndarray | dict[str, float] | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    camera: str = "front",
) -> np.ndarray:
    """One RGB frame of configuration ``q`` (default: the rest pose)."""
    with Renderer(robot, size=size, camera=camera) as r:
        return r.render(q)


def save_png(path: str | Path, frame: np.ndarray) -> Path:
    """Write one RGB uint8 frame (H, W, 3) as PNG; returns the path."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.asarray(frame, dtype=np.uint8), extension=".png")
    return path


def save_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: int = 30) -> Path:
    """Write RGB uint8 frames as an H.264 MP4 (imageio-ffmpeg's bundled ffmpeg); returns the path.

    Frame width and height should be even (H.264 with yuv420p); odd sizes are padded by one pixel.
    """
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(
        path, fps=fps, codec="libx264", macro_block_size=1, pixelformat="yuv420p", ffmpeg_log_level="error"
    )
    try:
        for frame in frames:
            frame = np.asarray(frame, dtype=np.uint8)
            pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
            if pad_h or pad_w:
                frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")
            writer.append_data(frame)
    finally:
        writer.close()
    return path
