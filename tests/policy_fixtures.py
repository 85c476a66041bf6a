"""Tiny HPose-schema LeRobotDatasets for the policy tests (independent of the dataset builder).

Exactly the DESIGN schema: ``observation.state`` (77,) float32 named by
``skeleton.state_feature_names()``, ``observation.goal`` (21,) = end-effectors of the next state,
``action`` (77,) = the next state, ``task`` = a situation sentence, integer fps. The motion is a
smooth synthetic arm-waving skeleton (each episode: its own arm, frequency and heading) with unit,
sign-canonical quaternions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_hube import skeleton as sk

# (situation, waving arm, frequency Hz, heading rad): different sentences go with different motion.
EPISODES: tuple[tuple[str, str, float, float], ...] = (
    ("A person waves goodbye to a friend with the right hand.", "r", 1.0, 0.0),
    ("A person raises the left arm slowly to greet someone across the room.", "l", 0.5, 0.6),
    ("A person waves both arms quickly to attract attention.", "both", 1.5, -0.4),
    ("A person stands still and relaxed with the arms hanging down.", "none", 0.0, 1.2),
)

# Rest skeleton (m), pelvis at the origin of its own frame, facing +x, z up.
_REST = {
    "pelvis": (0.0, 0.0, 0.0),
    "neck": (0.0, 0.0, 0.50),
    "head": (0.0, 0.0, 0.68),
    "l_shoulder": (0.0, 0.18, 0.45),
    "l_elbow": (0.0, 0.18, 0.17),
    "l_wrist": (0.0, 0.18, -0.08),
    "l_hand": (0.0, 0.18, -0.08),
    "r_shoulder": (0.0, -0.18, 0.45),
    "r_elbow": (0.0, -0.18, 0.17),
    "r_wrist": (0.0, -0.18, -0.08),
    "r_hand": (0.0, -0.18, -0.08),
}


def skeleton_frame(t: float, arm: str, freq: float, heading: float, origin=(0.0, 0.0, 0.95)) -> np.ndarray:
    """(11, 7) poses at time ``t`` s: arms abduct about the forward axis and elbows flex, the torso
    sways; everything then yawed by ``heading`` and placed at ``origin``."""
    poses = np.zeros((sk.NUM_KEYPOINTS, 7))
    for k, p in _REST.items():
        poses[sk.KEYPOINT_INDEX[k], :3] = p
        poses[sk.KEYPOINT_INDEX[k], 3:] = sk.IDENTITY_QUAT
    phase = 2 * np.pi * freq * t
    for side, sign in (("l", 1.0), ("r", -1.0)):
        active = arm in (side, "both")
        abduct = (1.2 * (0.5 - 0.5 * np.cos(phase)) + 0.3) if active else 0.05 * np.sin(0.3 * t + sign)
        flex = 0.6 * (0.5 - 0.5 * np.cos(2 * phase)) if active else 0.1
        q_upper = sk.quat_from_axis_angle(np.array([sign * 1.0, 0.0, 0.0]), abduct)  # about +x (left arm up)
        q_fore = sk.quat_multiply(q_upper, sk.quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), -flex))
        q_hand = sk.quat_multiply(
            q_fore, sk.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.2 * np.sin(phase))
        )
        sh = poses[sk.KEYPOINT_INDEX[f"{side}_shoulder"], :3]
        elbow = sh + sk.quat_rotate(q_upper, np.array([0.0, 0.0, -0.28]))
        wrist = elbow + sk.quat_rotate(q_fore, np.array([0.0, 0.0, -0.25]))
        for name, pos, q in (
            ("shoulder", sh, q_upper),
            ("elbow", elbow, q_upper),
            ("wrist", wrist, q_fore),
            ("hand", wrist, q_hand),
        ):
            poses[sk.KEYPOINT_INDEX[f"{side}_{name}"]] = np.concatenate((pos, q))
    # Torso sway about the pelvis (small pitch), then heading and placement of the whole body.
    sway = sk.quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.08 * np.sin(0.7 * t))
    yaw = sk.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), heading)
    upper = [i for i in range(sk.NUM_KEYPOINTS) if i != 0]
    poses[upper, :3] = sk.quat_rotate(sway, poses[upper, :3])
    poses[upper, 3:] = sk.quat_multiply(np.broadcast_to(sway, (len(upper), 4)), poses[upper, 3:])
    poses[:, :3] = sk.quat_rotate(yaw, poses[:, :3]) + np.asarray(origin)
    poses[:, 3:] = sk.quat_multiply(np.broadcast_to(yaw, (sk.NUM_KEYPOINTS, 4)), poses[:, 3:])
    return sk.canonicalize_poses(poses)


def episode_states(arm: str, freq: float, heading: float, frames: int, fps: int) -> np.ndarray:
    """(frames, 11, 7) poses of one episode."""
    origin = (0.3 * np.cos(heading), 0.3 * np.sin(heading), 0.95)
    return np.stack([skeleton_frame(i / fps, arm, freq, heading, origin) for i in range(frames)])


def hpose_features(goal: bool = True) -> dict:
    feats = {
        "observation.state": {
            "dtype": "float32",
            "shape": (sk.STATE_DIM,),
            "names": sk.state_feature_names(),
        },
        "action": {"dtype": "float32", "shape": (sk.STATE_DIM,), "names": sk.state_feature_names()},
    }
    if goal:
        feats["observation.goal"] = {
            "dtype": "float32",
            "shape": (sk.GOAL_DIM,),
            "names": sk.goal_feature_names(),
        }
    return feats


def build_tiny_hpose(
    root: str | Path,
    repo_id: str = "local/hube-tiny",
    *,
    episodes: int = 2,
    frames: int = 40,
    fps: int = 20,
    with_goal: bool = True,
):
    """Write a tiny HPose-schema LeRobotDataset under ``root`` and return it (reopened, read mode).

    Each episode has ``frames`` clip frames; as in HPose the last one is dropped (it has no next
    state), so the dataset holds ``frames - 1`` frames per episode.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset.create(
        repo_id, fps=fps, root=root, features=hpose_features(with_goal), use_videos=False
    )
    for text, arm, freq, heading in EPISODES[:episodes]:
        s = episode_states(arm, freq, heading, frames, fps).reshape(frames, sk.STATE_DIM).astype(np.float32)
        for t in range(frames - 1):
            frame = {"observation.state": s[t], "action": s[t + 1], "task": text}
            if with_goal:
                frame["observation.goal"] = (
                    s[t + 1].reshape(sk.NUM_KEYPOINTS, 7)[list(sk.END_EFFECTOR_INDICES)].reshape(-1)
                )
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return LeRobotDataset(repo_id, root=root)
