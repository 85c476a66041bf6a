"""HPose skeleton: the paper's 11 upper-body keypoints, their bones, and pose/quaternion helpers.

Everything that names a keypoint or a bone reads it from here (state/action layouts, goal layout,
robot specs, plots, metrics). Pure numpy; imports nothing else of this project.

Conventions (DESIGN.md):
    * right-handed, z up, x forward, y left; metres; radians.
    * a pose is 7 numbers: position ``xyz`` then a unit quaternion ``xyzw`` (scipy and Pinocchio
      ``coeffs()`` order), stored sign-canonical (``w >= 0``). MuJoCo uses ``wxyz``: convert with
      :func:`xyzw_to_wxyz` / :func:`wxyz_to_xyzw` at that boundary only.
    * keypoint orientations are anatomical: the identity in the rest pose (upright, facing +x, arms
      hanging at the sides, palms facing the thighs), identical for humans and robots.
    * ``*_hand`` shares the wrist's position and carries the hand segment's orientation; ``*_wrist``
      carries the forearm's orientation.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

KEYPOINTS: tuple[str, ...] = (
    "pelvis",
    "neck",
    "head",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "l_hand",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "r_hand",
)
NUM_KEYPOINTS = len(KEYPOINTS)
KEYPOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(KEYPOINTS)}

END_EFFECTORS: tuple[str, ...] = ("head", "l_hand", "r_hand")
END_EFFECTOR_INDICES: tuple[int, ...] = tuple(KEYPOINT_INDEX[k] for k in END_EFFECTORS)

POSE_DIM = 7
POSE_FIELDS: tuple[str, ...] = ("x", "y", "z", "qx", "qy", "qz", "qw")
STATE_DIM = NUM_KEYPOINTS * POSE_DIM  # 77
GOAL_DIM = len(END_EFFECTORS) * POSE_DIM  # 21


class BoneType(StrEnum):
    """How a bone's length behaves: ``floating`` changes with pose (spine, collar), ``fixed`` is rigid,
    ``zero`` carries orientation only (wrist -> hand share a position)."""

    FLOATING = "floating"
    FIXED = "fixed"
    ZERO = "zero"


@dataclass(frozen=True)
class Bone:
    parent: str
    child: str
    type: BoneType

    @property
    def name(self) -> str:
        return f"{self.parent}->{self.child}"


# Parent before child: walking this tuple in order visits the tree from the pelvis outwards.
BONES: tuple[Bone, ...] = (
    Bone("pelvis", "neck", BoneType.FLOATING),
    Bone("neck", "head", BoneType.FIXED),
    Bone("neck", "l_shoulder", BoneType.FLOATING),
    Bone("l_shoulder", "l_elbow", BoneType.FIXED),
    Bone("l_elbow", "l_wrist", BoneType.FIXED),
    Bone("l_wrist", "l_hand", BoneType.ZERO),
    Bone("neck", "r_shoulder", BoneType.FLOATING),
    Bone("r_shoulder", "r_elbow", BoneType.FIXED),
    Bone("r_elbow", "r_wrist", BoneType.FIXED),
    Bone("r_wrist", "r_hand", BoneType.ZERO),
)
BONE_NAMES: tuple[str, ...] = tuple(b.name for b in BONES)
# Index pairs (parent, child) into KEYPOINTS, in BONES order, for vectorised bone maths.
BONE_INDEX_PAIRS: np.ndarray = np.array(
    [(KEYPOINT_INDEX[b.parent], KEYPOINT_INDEX[b.child]) for b in BONES], dtype=np.int64
)
PARENT: dict[str, str | None] = {"pelvis": None, **{b.child: b.parent for b in BONES}}

# Observation groups for the policy's ablation masks (the paper's observation ablation).
OBSERVATION_GROUPS: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis",),
    "neck": ("neck", "head"),
    "shoulders": ("l_shoulder", "r_shoulder"),
    "elbows": ("l_elbow", "r_elbow"),
    "wrists": ("l_wrist", "r_wrist"),
    "hands": ("l_hand", "r_hand"),
}


def state_feature_names() -> list[str]:
    """Names of the 77 state/action dimensions: ``<keypoint>.<x|y|z|qx|qy|qz|qw>``."""
    return [f"{k}.{f}" for k in KEYPOINTS for f in POSE_FIELDS]


def goal_feature_names() -> list[str]:
    """Names of the 21 goal dimensions (head, l_hand, r_hand poses)."""
    return [f"{k}.{f}" for k in END_EFFECTORS for f in POSE_FIELDS]


class PoseError(ValueError):
    """An array that should hold poses has the wrong shape, non-finite values or non-unit quaternions."""


# ---------------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------------


def validate_poses(
    poses: np.ndarray,
    num_keypoints: int | None = NUM_KEYPOINTS,
    *,
    what: str = "poses",
    unit_tol: float = 1e-3,
) -> np.ndarray:
    """Check ``poses`` is ``(..., num_keypoints, 7)`` (or flat ``(..., num_keypoints*7)``), finite, with
    unit quaternions; return it as float64 ``(..., K, 7)``.

    Raises :class:`PoseError` naming the problem and the fix.
    """
    arr = np.asarray(poses, dtype=np.float64)
    if num_keypoints is not None and arr.ndim >= 1 and arr.shape[-1] == num_keypoints * POSE_DIM:
        arr = arr.reshape(*arr.shape[:-1], num_keypoints, POSE_DIM)
    if arr.ndim < 2 or arr.shape[-1] != POSE_DIM or (num_keypoints is not None and arr.shape[-2] != num_keypoints):
        want = f"(..., {num_keypoints}, 7) or (..., {num_keypoints * 7})" if num_keypoints else "(..., K, 7)"
        raise PoseError(f"{what}: expected shape {want} (xyz + quaternion xyzw per keypoint), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise PoseError(f"{what}: non-finite value (NaN or inf) at index {tuple(int(i) for i in bad)}; fill or drop those frames")
    norms = np.linalg.norm(arr[..., 3:], axis=-1)
    worst = float(np.max(np.abs(norms - 1.0))) if norms.size else 0.0
    if worst > unit_tol:
        raise PoseError(
            f"{what}: quaternions must be unit length (xyzw), the worst has norm {1.0 + worst:.6f}; "
            "normalise them (lerobot_hube.skeleton.quat_normalize) before passing them in"
        )
    return arr


# ---------------------------------------------------------------------------------------------------
# Quaternions (xyzw, Hamilton convention, active rotations), vectorised over leading axes
# ---------------------------------------------------------------------------------------------------

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit-normalise quaternions; raises :class:`PoseError` on zero-length ones."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise PoseError("quaternion of zero length cannot be normalised")
    return q / n


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Sign-canonical form (w >= 0): q and -q are the same rotation; storage uses w >= 0."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b, then a) for xyzw quaternions."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate((-q[..., :3], q[..., 3:]), axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit xyzw quaternions."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        (
            np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)), axis=-1),
            np.stack((2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)), axis=-1),
            np.stack((2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)), axis=-1),
        ),
        axis=-2,
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Sign-canonical unit xyzw quaternions from rotation matrices (..., 3, 3).

    Branch-free Shepperd: the four candidates, each computed by dividing by one of 4|w|, 4|x|, 4|y|,
    4|z| (from the diagonal), are formed at once and the one with the largest divisor is kept, so
    the division is always well conditioned (no Python loop: this runs in every FK call).
    """
    m = np.asarray(m, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2
    sq = np.stack((1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22), -1)
    two_abs = np.sqrt(np.maximum(sq, 0.0))  # 2|w|, 2|x|, 2|y|, 2|z|
    # Row i: (x, y, z, w) times 2 * two_abs[i], from the symmetric/antisymmetric parts.
    cand = np.stack(
        (
            np.stack((m21 - m12, m02 - m20, m10 - m01, sq[..., 0]), -1),
            np.stack((sq[..., 1], m10 + m01, m02 + m20, m21 - m12), -1),
            np.stack((m10 + m01, sq[..., 2], m12 + m21, m02 - m20), -1),
            np.stack((m20 + m02, m21 + m12, sq[..., 3], m10 - m01), -1),
        ),
        -2,
    )
    best = np.argmax(two_abs, axis=-1)[..., None, None]
    q = np.take_along_axis(cand, np.broadcast_to(best, (*best.shape[:-2], 1, 4)), axis=-2)[..., 0, :]
    q = q / np.take_along_axis(2.0 * two_abs, best[..., 0], axis=-1)
    return quat_canonical(q / np.linalg.norm(q, axis=-1, keepdims=True))


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad) between rotations: ``2 * acos(|<a, b>|)``, in [0, pi]."""
    dot = np.abs(np.sum(np.asarray(a, dtype=np.float64) * np.asarray(b, dtype=np.float64), axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def quat_slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation from ``a`` (t=0) to ``b`` (t=1) along the shorter arc."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    t = t[..., None]  # (...,) or scalar -> broadcast over the 4 components
    near = sin_theta < 1e-8
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return quat_normalize(wa * a + wb * b)


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` (rad) about unit ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate((axis * np.sin(half), np.cos(half)), axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """For MuJoCo (wxyz)."""
    q = np.asarray(q)
    return np.concatenate((q[..., 3:4], q[..., :3]), axis=-1)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """From MuJoCo (wxyz)."""
    q = np.asarray(q)
    return np.concatenate((q[..., 1:], q[..., :1]), axis=-1)


# ---------------------------------------------------------------------------------------------------
# Poses and bones
# ---------------------------------------------------------------------------------------------------


def canonicalize_poses(poses: np.ndarray) -> np.ndarray:
    """Unit, sign-canonical quaternions in a ``(..., 7)`` pose array (positions untouched)."""
    poses = np.array(poses, dtype=np.float64, copy=True)
    poses[..., 3:] = quat_canonical(quat_normalize(poses[..., 3:]))
    return poses


def pose_inverse_transform(ref: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Express ``poses`` (..., K, 7) in the frame of ``ref`` (..., 7): ``ref^-1 * pose``."""
    ref = np.asarray(ref, dtype=np.float64)[..., None, :]
    poses = np.asarray(poses, dtype=np.float64)
    q_inv = quat_conjugate(ref[..., 3:])
    pos = quat_rotate(q_inv, poses[..., :3] - ref[..., :3])
    rot = quat_canonical(quat_multiply(np.broadcast_to(q_inv, poses[..., 3:].shape), poses[..., 3:]))
    return np.concatenate((pos, rot), axis=-1)


def pose_transform(ref: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Map ``poses`` (..., K, 7) given in the frame of ``ref`` (..., 7) back out: ``ref * pose``."""
    ref = np.asarray(ref, dtype=np.float64)[..., None, :]
    poses = np.asarray(poses, dtype=np.float64)
    q = np.broadcast_to(ref[..., 3:], poses[..., 3:].shape)
    pos = quat_rotate(q, poses[..., :3]) + ref[..., :3]
    rot = quat_canonical(quat_multiply(q, poses[..., 3:]))
    return np.concatenate((pos, rot), axis=-1)


def bone_vectors(poses: np.ndarray) -> np.ndarray:
    """Child minus parent positions, (..., num_bones, 3), in BONES order."""
    pos = np.asarray(poses, dtype=np.float64)[..., :3]
    return pos[..., BONE_INDEX_PAIRS[:, 1], :] - pos[..., BONE_INDEX_PAIRS[:, 0], :]


def bone_lengths(poses: np.ndarray) -> np.ndarray:
    """Bone lengths (m), (..., num_bones), in BONES order."""
    return np.linalg.norm(bone_vectors(poses), axis=-1)


def end_effector_poses(poses: np.ndarray) -> np.ndarray:
    """The goal part (head, l_hand, r_hand) of ``(..., 11, 7)`` poses: ``(..., 3, 7)``."""
    return np.asarray(poses)[..., list(END_EFFECTOR_INDICES), :]
