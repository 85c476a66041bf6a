"""Torch pose maths for the HuBE policy (xyzw quaternions, Hamilton product; the torch twin of the
numpy helpers in :mod:`lerobot_hube.skeleton`), vectorised over leading axes.

A pose is ``(..., 7)``: position (m) then a unit quaternion ``xyzw``.
"""

import torch
from torch import Tensor


def quat_mul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a * b`` (apply b, then a)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        dim=-1,
    )


def quat_normalize(q: Tensor, eps: float = 1e-8) -> Tensor:
    # linalg.vector_norm is what Tensor.norm runs, without its Python argument handling.
    return q / torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(eps)


def geodesic_angle(a: Tensor, b: Tensor) -> Tensor:
    """Rotation angle (rad) between unit quaternions: 2·acos(|<a, b>|), in [0, π]."""
    dot = (a * b).sum(-1).abs().clamp(max=1.0)
    return 2.0 * torch.acos(dot)


def chordal_distance(pred: Tensor, target: Tensor, eps: float = 1e-12) -> Tensor:
    """||pred - sign(<pred, target>)·target|| ≈ θ/2 for small angles θ; sign-invariant, smooth."""
    sign = torch.where((pred * target).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    return ((pred - sign * target).pow(2).sum(-1) + eps).sqrt()


# ---- Matrix forms used by the network (a handful of ops per call, fast at batch 1) ----------------
# q ⊗ p = L(q) p with L linear in q; R(q) (rotation matrix) is quadratic in q. Both are written as a
# product with constant tensors so that a whole batch costs one or two small matmuls.


def _left_basis() -> Tensor:
    eye = torch.eye(4, dtype=torch.float64)
    # L(e_i) @ p = e_i ⊗ p: columns of L(e_i) are e_i ⊗ e_j.
    return torch.stack([torch.stack([quat_mul(eye[i], eye[j]) for j in range(4)], -1) for i in range(4)])


def _rotation_basis() -> Tensor:
    """D (4, 4, 3, 3) with R(q) = Σ_ij q_i q_j D_ij for unit q (homogeneous quadratic form)."""

    def r_h(q: Tensor) -> Tensor:
        x, y, z, w = q
        return torch.stack(
            (
                torch.stack((w * w + x * x - y * y - z * z, 2 * (x * y - z * w), 2 * (x * z + y * w))),
                torch.stack((2 * (x * y + z * w), w * w - x * x + y * y - z * z, 2 * (y * z - x * w))),
                torch.stack((2 * (x * z - y * w), 2 * (y * z + x * w), w * w - x * x - y * y + z * z)),
            )
        )

    eye = torch.eye(4, dtype=torch.float64)
    d = torch.zeros(4, 4, 3, 3, dtype=torch.float64)
    for i in range(4):
        d[i, i] = r_h(eye[i])
        for j in range(i + 1, 4):
            # r_h(e_i + e_j) - r_h(e_i) - r_h(e_j) is the whole q_i q_j coefficient; split it over ij and ji.
            cross = r_h(eye[i] + eye[j]) - r_h(eye[i]) - r_h(eye[j])
            d[i, j] = d[j, i] = cross / 2.0
    return d


LEFT_BASIS = _left_basis().reshape(4, 16).float()  # q (B,4) @ LEFT_BASIS -> L(q) flattened (B,16)
ROTATION_BASIS = _rotation_basis().reshape(16, 9).float()  # (q qᵀ) flattened (B,16) @ it -> R(q) (B,9)


def frame_matrices(q: Tensor, left_basis: Tensor, rotation_basis: Tensor) -> tuple[Tensor, Tensor]:
    """``(R, L)`` of unit quaternions ``q`` (B, 4): rotation matrices (B,3,3) and left-product matrices (B,4,4)."""
    b = q.shape[0]
    rot = ((q[:, :, None] * q[:, None, :]).reshape(b, 16) @ rotation_basis).reshape(b, 3, 3)
    left = (q @ left_basis).reshape(b, 4, 4)
    return rot, left


def local_from_world(
    p0: Tensor, rot: Tensor, left: Tensor, pos: Tensor, quat: Tensor
) -> tuple[Tensor, Tensor]:
    """Positions (B,K,3) and unit quaternions (B,K,4) into the frame (p0 (B,1,3), R, L): R^T(p - p0), q0⁻¹q."""
    q = quat @ left  # rows: (L(q0)^T q)^T = (q0⁻¹ ⊗ q)^T, since L(q0)^T = L(q0⁻¹) for unit q0
    return (pos - p0) @ rot, torch.where(q[..., 3:] < 0, -q, q)


def world_from_local(
    p0: Tensor, rot: Tensor, left: Tensor, pos: Tensor, quat: Tensor
) -> tuple[Tensor, Tensor]:
    """Inverse of :func:`local_from_world`: R p + p0, q0 ⊗ q (sign-canonical)."""
    q = quat @ left.transpose(1, 2)
    return pos @ rot.transpose(1, 2) + p0, torch.where(q[..., 3:] < 0, -q, q)


# ---- Whole poses at once (the network's hot path: a few ops for all 14 poses of a batch) ------------
# A pose row (p, q) maps to a frame (p0, q0) as (p - p0) R + (0, q L): with the block matrix
# M = diag(R, L) (7, 7) that is one batched product (x - (p0, 0)) @ M, and M itself is one product of
# the outer square of e = (q0, 1) with a constant basis (R quadratic in q0, L linear in q0).


def _frame_basis() -> Tensor:
    """F (5, 5, 7, 7) with diag(R(q), L(q)) = Σ_ij e_i e_j F_ij for e = (q, 1), q unit (B, 4)."""
    f = torch.zeros(5, 5, 7, 7, dtype=torch.float64)
    f[:4, :4, :3, :3] = _rotation_basis()
    f[:4, 4, 3:, 3:] = _left_basis()  # the e_i · 1 terms: L is linear in q
    return f


FRAME_BASIS_64 = _frame_basis().reshape(25, 49)  # (e eᵀ) flattened (B,25) @ it -> diag(R, L) (B,49)
FRAME_BASIS = FRAME_BASIS_64.float()
# The factor of a pose row that negates only its quaternion, and the factor that keeps it.
QUAT_FLIP = torch.tensor([[1.0] * 3 + [-1.0] * 4, [1.0] * 7])


def frame_block(q: Tensor, frame_basis: Tensor) -> Tensor:
    """``diag(R, L)`` (B, 7, 7) of unit quaternions ``q`` (B, 4): R as in :func:`frame_matrices`, L likewise."""
    b = q.shape[0]
    e = torch.nn.functional.pad(q, (0, 1), value=1.0)
    return torch.mm((e.unsqueeze(2) * e.unsqueeze(1)).view(b, 25), frame_basis).view(b, 7, 7)


def normalize_pose_quats(poses: Tensor, canonical: bool, eps: float = 1e-8) -> Tensor:
    """Poses (..., 7) with their quaternions divided by their norm (clamped at ``eps``), and with
    ``canonical`` also sign-flipped to w >= 0 (the rule of :func:`local_from_world`)."""
    quat = poses[..., 3:]
    norm = torch.linalg.vector_norm(quat, dim=-1, keepdim=True).clamp_min(eps)
    if canonical:
        norm = torch.where(quat[..., 3:] < 0, -norm, norm)
    return torch.cat((poses[..., :3], quat / norm), -1)


def canonical_pose_signs(poses: Tensor, quat_flip: Tensor) -> Tensor:
    """Poses (..., 7) with each quaternion negated where its w < 0 (positions untouched).

    ``quat_flip`` is (2, 7): the row factors ``QUAT_FLIP`` (negate the quaternion) and all ones.
    """
    return poses * torch.where(poses[..., 6:] < 0, quat_flip[0], quat_flip[1])
