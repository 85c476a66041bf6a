"""Anatomical segment frames: from joint/marker positions (Gram-Schmidt) or from source rotations.

Every HPose keypoint carries the orientation of an anatomical segment, expressed in the world frame
(z up, x forward, y left) and defined so that it is the identity in the rest pose: standing upright,
facing +x, arms hanging at the sides, palms facing the thighs (``lerobot_hube.skeleton``). The
segment each keypoint carries is the one that ends at it::

    pelvis -> pelvis        neck, l/r_shoulder -> thorax      head -> head
    l/r_elbow -> upper arm  l/r_wrist -> forearm              l/r_hand -> hand

A frame is a rotation matrix whose *columns* are the segment's x (forward), y (left) and z (up)
axes in world coordinates, so at rest every frame is ``I``.

Positions-only sources (HumanML3D, KIT-ML, C3D markers) build each frame by Gram-Schmidt from two
directions measured on the body: a primary axis (usually along the bone, e.g. upper arm ``z`` =
unit(shoulder - elbow)) kept exactly, and a secondary one (e.g. the elbow-flexion axis for ``y``)
made orthogonal to it; the third axis completes a right-handed frame. Sources with rotations
(DeepMimic, BVH, SMPL) give segment rotations ``R_src(t)`` in their own convention; a constant
per-segment calibration ``C = R_src(rest)^T R_anat(rest)`` maps them to anatomical frames,
``R(t) = R_src(t) C``, which is exactly ``R_anat(rest)`` (normally ``I``) in the rest pose.
"""

from __future__ import annotations

import numpy as np

from lerobot_hube.skeleton import KEYPOINTS, NUM_KEYPOINTS, matrix_to_quat

_AXES = {"x": 0, "y": 1, "z": 2}

# Which anatomical segment each keypoint carries (DESIGN: the segment that ends at it).
KEYPOINT_SEGMENT: dict[str, str] = {
    "pelvis": "pelvis",
    "neck": "thorax",
    "head": "head",
    "l_shoulder": "thorax",
    "l_elbow": "l_upper_arm",
    "l_wrist": "l_forearm",
    "l_hand": "l_hand",
    "r_shoulder": "thorax",
    "r_elbow": "r_upper_arm",
    "r_wrist": "r_forearm",
    "r_hand": "r_hand",
}
SEGMENTS: tuple[str, ...] = tuple(dict.fromkeys(KEYPOINT_SEGMENT.values()))


def _unit(v: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors and their original norms; zero vectors stay zero (callers check the norm)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps), n[..., 0]


def gram_schmidt(
    primary: np.ndarray,
    secondary: np.ndarray,
    primary_axis: str = "z",
    secondary_axis: str = "y",
    fallback: np.ndarray | None = None,
) -> np.ndarray:
    """Rotation matrices (..., 3, 3) whose ``primary_axis`` column is unit(``primary``) and whose
    ``secondary_axis`` column is ``secondary`` made orthogonal to it (Gram-Schmidt).

    ``primary`` and ``secondary`` are (..., 3) directions in world coordinates (any length). Where
    ``secondary`` is (nearly) parallel to ``primary`` the frame is undefined; ``fallback`` (..., 3),
    if given, is used there instead (e.g. the torso's left axis for a straight arm).
    """
    if primary_axis == secondary_axis:
        raise ValueError("primary_axis and secondary_axis must differ")
    a, _ = _unit(np.asarray(primary, dtype=np.float64))
    s = np.asarray(secondary, dtype=np.float64)
    b = s - np.sum(s * a, axis=-1, keepdims=True) * a
    b, nb = _unit(b)
    if fallback is not None:
        f = np.broadcast_to(np.asarray(fallback, dtype=np.float64), b.shape)
        fb = f - np.sum(f * a, axis=-1, keepdims=True) * a
        fb, _ = _unit(fb)
        scale = np.linalg.norm(s, axis=-1)
        weak = nb < 1e-3 * np.maximum(scale, 1e-12)
        b = np.where(weak[..., None], fb, b)
    i, j = _AXES[primary_axis], _AXES[secondary_axis]
    k = 3 - i - j
    # Right-handed completion: e_k = e_i x e_j when (i, j, k) is a cyclic order of (x, y, z).
    c = np.cross(a, b) if (j - i) % 3 == 1 else np.cross(b, a)
    out = np.empty((*a.shape[:-1], 3, 3))
    out[..., :, i] = a
    out[..., :, j] = b
    out[..., :, k] = c
    return out


def blend_axis(preferred: np.ndarray, reliability: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``w * unit(preferred) + (1 - w) * unit(fallback)`` with ``w = clip(reliability, 0, 1)``.

    Used for the elbow-flexion axis, which is undefined for a straight arm: blend it towards the
    torso's left axis as the elbow straightens, so the frame stays continuous.
    """
    p, _ = _unit(np.asarray(preferred, dtype=np.float64))
    f, _ = _unit(np.asarray(fallback, dtype=np.float64))
    w = np.clip(np.asarray(reliability, dtype=np.float64), 0.0, 1.0)[..., None]
    return w * p + (1.0 - w) * f


def calibration_from_rest(raw_rest: np.ndarray, anatomical_rest: np.ndarray | None = None) -> np.ndarray:
    """Constant segment calibrations ``C = R_raw(rest)^T R_anat(rest)`` (..., 3, 3).

    ``raw_rest`` holds the source's segment rotations in the rest pose; ``anatomical_rest`` the
    anatomical frames there (default identity). Then ``raw @ C`` is anatomical at every frame.
    """
    raw_rest = np.asarray(raw_rest, dtype=np.float64)
    target = np.eye(3) if anatomical_rest is None else np.asarray(anatomical_rest, dtype=np.float64)
    return np.swapaxes(raw_rest, -1, -2) @ target


def apply_calibration(raw: np.ndarray, calibration: np.ndarray) -> np.ndarray:
    """Anatomical frames ``R(t) = R_raw(t) C`` (body-fixed offset: multiply on the right)."""
    return np.asarray(raw, dtype=np.float64) @ np.asarray(calibration, dtype=np.float64)


def poses_from_frames(positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Stack keypoint positions (T, 11, 3) and frames (T, 11, 3, 3) into poses (T, 11, 7), xyzw, w >= 0."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[-2:] != (NUM_KEYPOINTS, 3) or rotations.shape[-3:] != (NUM_KEYPOINTS, 3, 3):
        raise ValueError(
            f"expected (T, 11, 3) positions and (T, 11, 3, 3) frames, got {positions.shape} and {rotations.shape}"
        )
    return np.concatenate((positions, matrix_to_quat(rotations)), axis=-1)


def segment_frames_to_keypoints(segment_frames: dict[str, np.ndarray]) -> np.ndarray:
    """Per-keypoint frames (T, 11, 3, 3) from per-segment frames (see :data:`KEYPOINT_SEGMENT`)."""
    missing = [s for s in SEGMENTS if s not in segment_frames]
    if missing:
        raise ValueError(f"segment frames missing for {missing}")
    return np.stack([segment_frames[KEYPOINT_SEGMENT[k]] for k in KEYPOINTS], axis=-3)


# Elbow flexion (rad) below which the flexion axis is blended towards the torso's left axis.
STRAIGHT_ARM_BLEND_RAD = np.deg2rad(25.0)


def keypoints_from_joint_positions(joints: dict[str, np.ndarray]) -> np.ndarray:
    """HPose poses (T, 11, 7) from joint-centre positions only (z up, metres, world frame).

    ``joints`` maps names to (T, 3) arrays: ``pelvis, l_hip, r_hip, neck, head, l_shoulder, l_elbow,
    l_wrist, r_shoulder, r_elbow, r_wrist`` are required; ``spine`` (upper spine, below the neck)
    and ``l_hand_tip``/``r_hand_tip`` are optional. Frames (Gram-Schmidt, primary axis first):

    * pelvis: y = l_hip - r_hip, z from pelvis -> neck;   thorax: z = neck - spine (or pelvis),
      y = l_shoulder - r_shoulder;   head: z = head - neck, y = thorax y (head yaw is not visible);
    * upper arm: z = shoulder - elbow, y = elbow-flexion axis (upper x forearm), blended to the
      thorax's y as the arm straightens; forearm: z = elbow - wrist, same y (pronation not visible);
    * hand: z = wrist - hand tip, y = forearm y; without a tip the hand carries the forearm's frame.

    At rest (upright, facing +x, arms hanging, palms in) every frame is the identity by construction.
    """
    required = (
        "pelvis",
        "l_hip",
        "r_hip",
        "neck",
        "head",
        "l_shoulder",
        "l_elbow",
        "l_wrist",
        "r_shoulder",
        "r_elbow",
        "r_wrist",
    )
    missing = [j for j in required if j not in joints]
    if missing:
        raise ValueError(f"joint positions missing for {missing}")
    j = {k: np.asarray(v, dtype=np.float64) for k, v in joints.items()}
    up_spine = j["neck"] - j.get("spine", j["pelvis"])
    pelvis = gram_schmidt(j["l_hip"] - j["r_hip"], j["neck"] - j["pelvis"], "y", "z")
    thorax = gram_schmidt(up_spine, j["l_shoulder"] - j["r_shoulder"], "z", "y", fallback=pelvis[..., :, 1])
    head = gram_schmidt(j["head"] - j["neck"], thorax[..., :, 1], "z", "y", fallback=thorax[..., :, 0])
    seg = {"pelvis": pelvis, "thorax": thorax, "head": head}
    for side in ("l", "r"):
        upper = j[f"{side}_shoulder"] - j[f"{side}_elbow"]
        fore = j[f"{side}_wrist"] - j[f"{side}_elbow"]
        flex_axis = np.cross(upper, fore)
        _, nu = _unit(upper)
        _, nf = _unit(fore)
        sin_inner = np.linalg.norm(flex_axis, axis=-1) / np.maximum(nu * nf, 1e-12)
        # sin of the inner elbow angle ~ sin(flexion) for flexion < 90 deg; full weight beyond the threshold
        reliability = sin_inner / np.sin(STRAIGHT_ARM_BLEND_RAD)
        y_axis = blend_axis(flex_axis, reliability, thorax[..., :, 1])
        seg[f"{side}_upper_arm"] = gram_schmidt(upper, y_axis, "z", "y", fallback=thorax[..., :, 1])
        forearm = gram_schmidt(-fore, y_axis, "z", "y", fallback=thorax[..., :, 1])
        seg[f"{side}_forearm"] = forearm
        tip = j.get(f"{side}_hand_tip")
        seg[f"{side}_hand"] = (
            forearm
            if tip is None
            else gram_schmidt(
                j[f"{side}_wrist"] - tip, forearm[..., :, 1], "z", "y", fallback=forearm[..., :, 0]
            )
        )
    positions = np.stack(
        [
            j["pelvis"], j["neck"], j["head"],
            j["l_shoulder"], j["l_elbow"], j["l_wrist"], j["l_wrist"],
            j["r_shoulder"], j["r_elbow"], j["r_wrist"], j["r_wrist"],
        ],
        axis=-2,
    )  # fmt: skip
    return poses_from_frames(positions, segment_frames_to_keypoints(seg))


# Y-up source axes (x forward, y up, z right: DeepMimic, C3D from Vicon, HumanML3D after its own
# "facing" convention) -> HPose (x forward, y left, z up): x' = x, y' = -z, z' = y. A proper rotation.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def change_basis_points(points: np.ndarray, basis: np.ndarray = Y_UP_TO_Z_UP) -> np.ndarray:
    """Points (..., 3) from a source frame into HPose axes: ``p' = M p``."""
    return np.asarray(points, dtype=np.float64) @ basis.T


def change_basis_rotations(rot: np.ndarray, basis: np.ndarray = Y_UP_TO_Z_UP) -> np.ndarray:
    """Rotations (..., 3, 3) into HPose axes: ``R' = M R M^T`` (the same physical rotation)."""
    return basis @ np.asarray(rot, dtype=np.float64) @ basis.T


def twist_calibration(child: np.ndarray, parent: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Calibration ``C = Rz(phi)`` (3, 3) about the child's long (z) axis for takes without a rest pose.

    For a forearm (child) under its upper arm (parent), or a hand under its forearm, the neutral
    posture has the child's y axis in the plane of the parent's y axis (no pronation, no twist).
    ``phi_t`` is the angle, about the child's z, from the child's y to the parent's y projected on
    the plane normal to the child's z; ``phi`` is their weighted circular mean, so that after
    ``child @ C`` the take's average twist is zero. Rest-pose calibration
    (:func:`calibration_from_rest`) is preferred where a source has a rest frame.
    """
    child = np.asarray(child, dtype=np.float64)
    parent_y = np.asarray(parent, dtype=np.float64)[..., :, 1]
    # Parent y in child coordinates; its x/y components give the twist angle about child z.
    local = np.einsum("tji,tj->ti", child, parent_y)
    phi_t = np.arctan2(-local[:, 0], local[:, 1])
    w = np.ones(len(phi_t)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w * np.hypot(local[:, 0], local[:, 1])  # ill-defined where parent y ~ child z
    phi = float(np.arctan2(np.sum(w * np.sin(phi_t)), np.sum(w * np.cos(phi_t))))
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
