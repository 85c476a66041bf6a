"""The paper's pose metrics, by the names used in code, reports and issues (DESIGN.md "Metrics").

All functions take poses ``(..., 11, 7)`` (xyz in metres, xyzw unit quaternions) and reduce over
every leading axis:

* MPJPE (m): mean Euclidean distance between corresponding keypoint positions.
* MPJOE (rad): mean geodesic angle ``2 acos(|<q1, q2>|)`` between corresponding orientations.
* each over E-A (end-effectors: head, l_hand, r_hand) and H-S (all 11 keypoints).
* bone-size stability (m): mean ``|bone length(generated) - bone length(body)|``, separately over
  fixed and floating bones (zero-length bones carry no length).
"""

from __future__ import annotations

import numpy as np

from lerobot_hube.skeleton import (
    BONES,
    END_EFFECTOR_INDICES,
    BoneType,
    bone_lengths,
    quat_angle,
    validate_poses,
)

SUBSETS: dict[str, tuple[int, ...]] = {"E-A": END_EFFECTOR_INDICES, "H-S": tuple(range(11))}


def mpjpe(pred: np.ndarray, target: np.ndarray, subset: str = "H-S") -> float:
    """Mean per-joint position error (m) over ``subset`` ("E-A" or "H-S")."""
    idx = list(SUBSETS[subset])
    p, t = validate_poses(pred, what="pred"), validate_poses(target, what="target")
    return float(np.mean(np.linalg.norm(p[..., idx, :3] - t[..., idx, :3], axis=-1)))


def mpjoe(pred: np.ndarray, target: np.ndarray, subset: str = "H-S") -> float:
    """Mean per-joint orientation error (rad, geodesic) over ``subset`` ("E-A" or "H-S")."""
    idx = list(SUBSETS[subset])
    p, t = validate_poses(pred, what="pred"), validate_poses(target, what="target")
    return float(np.mean(quat_angle(p[..., idx, 3:], t[..., idx, 3:])))


def bone_size_stability(pred: np.ndarray, body_lengths: dict[str, float]) -> dict[str, float]:
    """Mean |generated - body| bone length (m), for ``fixed`` and ``floating`` bones."""
    lengths = bone_lengths(validate_poses(pred, what="pred"))
    out = {}
    for kind in (BoneType.FIXED, BoneType.FLOATING):
        cols = [i for i, b in enumerate(BONES) if b.type is kind]
        ref = np.array([body_lengths[BONES[i].name] for i in cols])
        out[str(kind)] = float(np.mean(np.abs(lengths[..., cols] - ref)))
    return out


def pose_metrics(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """MPJPE and MPJOE over E-A and H-S, keyed like the report: ``MPJPE E-A`` ..."""
    return {
        f"{name} {subset}": fn(pred, target, subset)
        for name, fn in (("MPJPE", mpjpe), ("MPJOE", mpjoe))
        for subset in SUBSETS
    }
