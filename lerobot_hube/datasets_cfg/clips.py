"""Clips of HPose keypoint poses, resampling to an integer rate, and the episode frame.

A :class:`Clip` is one action segment of one source at a uniform rate: poses (T, 11, 7) in metres
and xyzw quaternions, world axes z up / x forward / y left, plus what the export records per
episode (source, clip id, base label, licence, split) and its situation sentences.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lerobot_hube.skeleton import (
    KEYPOINT_INDEX,
    canonicalize_poses,
    pose_inverse_transform,
    quat_normalize,
    quat_slerp,
    quat_to_matrix,
)


class DatasetError(Exception):
    """Bad HPose input (a source file, a recipe, a dataset folder): the message names it and the fix."""


@dataclass(frozen=True)
class Clip:
    clip_id: str  # unique within a dataset, e.g. "deepmimic/punch#0"
    poses: np.ndarray  # (T, 11, 7) float64
    fps: float
    source: str  # e.g. "deepmimic", "dart-c3d", "humanml3d"
    base_label: str  # short action label, e.g. "punch"
    licence: str
    sentences: tuple[str, ...] = ()
    split: str = "train"
    source_clip: str = ""  # the clip inside the source this segment was cut from
    extra: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def with_poses(self, poses: np.ndarray, fps: float | None = None) -> Clip:
        return replace(self, poses=poses, fps=self.fps if fps is None else fps)


def resample_poses(poses: np.ndarray, times: np.ndarray, fps: float) -> np.ndarray:
    """Resample poses (T, K, 7) given at ``times`` (T,) seconds to a uniform ``fps`` from ``times[0]``.

    Positions are interpolated linearly, orientations by SLERP between the two neighbouring samples
    (shorter arc), so every output quaternion is unit. The output covers ``[t0, t_end]``:
    ``floor((t_end - t0) * fps) + 1`` frames.
    """
    poses = np.asarray(poses, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if len(times) != len(poses) or len(times) < 2:
        raise DatasetError(
            f"resampling needs >= 2 poses with one time each, got {len(poses)} poses, {len(times)} times"
        )
    if np.any(np.diff(times) <= 0):
        raise DatasetError("resampling needs strictly increasing times")
    n = int(np.floor((times[-1] - times[0]) * fps + 1e-9)) + 1
    t_new = times[0] + np.arange(n) / fps
    idx = np.clip(np.searchsorted(times, t_new, side="right") - 1, 0, len(times) - 2)
    u = np.clip((t_new - times[idx]) / (times[idx + 1] - times[idx]), 0.0, 1.0)
    a, b = poses[idx], poses[idx + 1]
    pos = a[..., :3] + (b[..., :3] - a[..., :3]) * u[:, None, None]
    rot = quat_slerp(a[..., 3:], b[..., 3:], np.broadcast_to(u[:, None], a.shape[:2]))
    return canonicalize_poses(np.concatenate((pos, rot), axis=-1))


def resample_clip(clip: Clip, fps: int) -> Clip:
    """The clip at an integer rate (LeRobot requires integer fps)."""
    if abs(clip.fps - fps) < 1e-9:
        return clip
    times = np.arange(clip.num_frames) / clip.fps
    return clip.with_poses(resample_poses(clip.poses, times, fps), float(fps))


def heading_frame(pelvis_pose: np.ndarray) -> np.ndarray:
    """The episode frame (7,) from a pelvis pose: its position, and the yaw of its forward (x) axis.

    Only the heading is kept (z stays up): the episode frame is gravity-aligned.
    """
    pelvis_pose = np.asarray(pelvis_pose, dtype=np.float64)
    fwd = quat_to_matrix(pelvis_pose[3:])[:, 0]
    yaw = np.arctan2(fwd[1], fwd[0]) if np.hypot(fwd[0], fwd[1]) > 1e-9 else 0.0
    q = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return np.concatenate((pelvis_pose[:3], q))


def to_episode_frame(poses: np.ndarray) -> np.ndarray:
    """Poses (T, 11, 7) expressed in the episode frame of their first frame's pelvis."""
    ref = heading_frame(poses[0, KEYPOINT_INDEX["pelvis"]])
    out = pose_inverse_transform(ref, poses)
    out[..., 3:] = quat_normalize(out[..., 3:])
    return canonicalize_poses(out)
