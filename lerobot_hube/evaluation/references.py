"""Reference clips for an evaluation: the HPose episodes of one split, on one robot's body.

A built HPose dataset already holds every clip bone-scaled to the bodies it was built for; a robot
that is missing there gets the human episodes bone-scaled on the fly with the same algorithm.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_hube.datasets_cfg.export import read_provenance
from lerobot_hube.datasets_cfg.scaling import HUMAN, apply_body, robot_body
from lerobot_hube.evaluation.rollout import pelvis_local
from lerobot_hube.skeleton import NUM_KEYPOINTS, POSE_DIM


class EvaluationError(ValueError):
    """An evaluation was asked for something the dataset or checkpoint cannot give."""


@dataclass(frozen=True)
class ReferenceClip:
    clip_id: str
    task: str
    base_label: str
    poses: np.ndarray  # (T, 11, 7) pelvis-local, on the robot's body
    human: np.ndarray  # (T, 11, 7) pelvis-local, the human original (for pictures)
    fps: int


def _episode_poses(table, episode: int) -> np.ndarray:
    """All T poses of an episode: the T-1 states then the last action."""
    rows = np.flatnonzero(table["episode_index"] == episode)
    state = table["observation.state"][rows]
    last = table["action"][rows[-1]][None]
    return np.concatenate([state, last]).reshape(-1, NUM_KEYPOINTS, POSE_DIM).astype(np.float64)


def load_references(
    repo_id: str, root: str | Path | None, robot: str, split: str = "test", max_clips: int | None = None
) -> list[ReferenceClip]:
    """Reference clips of ``split`` on ``robot``'s body (dataset ``repo_id`` at ``root``)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    provenance = read_provenance(ds.root)
    table = ds.hf_dataset.with_format("numpy")[:]
    table = {k: np.asarray(v) for k, v in table.items() if k in ("episode_index", "observation.state", "action")}
    in_split = [p for p in provenance if p.get("split") == split]
    if not in_split:
        splits = sorted({p.get("split") for p in provenance})
        raise EvaluationError(f"no episode of split '{split}' in {ds.root}; it has splits {splits}")
    humans = {p["clip_id"]: p for p in in_split if p["body"] == HUMAN}
    on_robot = {p["clip_id"]: p for p in in_split if p["body"] == robot}
    body = None if on_robot else robot_body(robot)
    clips = []
    for clip_id, hp in sorted(humans.items()):
        human = _episode_poses(table, hp["episode_index"])
        if body is None:
            if clip_id not in on_robot:
                continue
            poses = _episode_poses(table, on_robot[clip_id]["episode_index"])
        else:
            poses = apply_body(human, body)
        clips.append(
            ReferenceClip(clip_id, hp["task"], hp.get("base_label", ""), pelvis_local(poses), pelvis_local(human), int(hp["fps"]))
        )
        if max_clips is not None and len(clips) >= max_clips:
            break
    if not clips:
        raise EvaluationError(f"no human episode of split '{split}' in {ds.root} to evaluate on")
    return clips
