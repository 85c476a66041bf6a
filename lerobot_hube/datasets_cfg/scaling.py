"""Bone scaling (the HuBE paper's Eq. 1 / Algorithm 1): a human clip re-proportioned to a target body.

Walk the bone tree from the pelvis (``skeleton.BONES`` lists parents before children). For each bone
``p -> c`` with unit direction ``d_t = (x_c - x_p) / |x_c - x_p|`` in the source frame ``t``::

    x'_pelvis = x_pelvis
    x'_c      = x'_p + L'_t d_t

and every orientation is carried over unchanged (the anatomical frames are body independent). The
target length ``L'_t`` depends on the bone type:

* fixed (neck->head, upper arm, forearm): ``L' = L_body``, the target body's rest length, in every
  frame (the source's own length, which jitters with marker noise, is discarded);
* floating (spine pelvis->neck, collar neck->shoulder): their length legitimately changes with pose
  (spine flexion, shoulder shrug), so it is scaled: ``L'_t = L_t * L_body / L_ref`` where ``L_ref``
  is the source clip's median length of that bone. The paper scales every bone by the body's
  lengths; keeping the floating bones' relative variation is our documented choice (a rigid robot
  torso reproduces it only approximately; the policy learns it);
* zero (wrist->hand): ``x'_c = x'_p``.

Everything is vectorised over frames: ten bone steps of (T, 3) array arithmetic.
:func:`scale_bones_loop` is the same algorithm one frame at a time in plain Python, the reference
the benchmark compares against.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from lerobot_hube.skeleton import BONE_INDEX_PAIRS, BONE_NAMES, BONES, BoneType, bone_lengths

_TYPES = np.array([{BoneType.FIXED: 0, BoneType.FLOATING: 1, BoneType.ZERO: 2}[b.type] for b in BONES])
HUMAN = "human"


@dataclass(frozen=True)
class Body:
    """A target body: ``human`` (the source's own proportions, ``lengths is None``) or a robot."""

    name: str
    lengths: np.ndarray | None  # (num_bones,) metres in BONES order, or None for the human original
    licence: str = ""

    @property
    def is_human(self) -> bool:
        return self.lengths is None


def lengths_array(lengths: Mapping[str, float]) -> np.ndarray:
    """Bone lengths dict (bone name -> m) as an array in BONES order; names every missing bone."""
    missing = [n for n in BONE_NAMES if n not in lengths]
    if missing:
        raise ValueError(f"bone lengths missing for {missing}")
    return np.array([float(lengths[n]) for n in BONE_NAMES])


def reference_lengths(poses: np.ndarray) -> np.ndarray:
    """Per-bone reference lengths of a source clip (median over frames), (num_bones,) m."""
    return np.median(bone_lengths(poses).reshape(-1, len(BONES)), axis=0)


CHUNK_FRAMES = 2048  # frames per block: the (11, 3, chunk) working set stays in cache


def scale_bones(poses: np.ndarray, target: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Bone-scale poses (..., 11, 7) to the body with bone lengths ``target`` (num_bones,) m.

    ``reference`` (num_bones,) is the source's floating-bone reference length (default: the median
    over the given frames). Orientations (``[..., 3:]``) are copied unchanged.

    Vectorised over frames in cache-sized blocks: each block is transposed to (keypoint, xyz, frame)
    so every step of the bone walk is a contiguous array operation over the block's frames.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[-2:] != (len(BONE_INDEX_PAIRS) + 1, 7):
        raise ValueError(f"poses must be (..., 11, 7), got {poses.shape}")
    target = np.asarray(target, dtype=np.float64)
    ref = reference_lengths(poses) if reference is None else np.asarray(reference, dtype=np.float64)
    lead = poses.shape[:-2]
    flat = poses.reshape(-1, *poses.shape[-2:])
    out = np.empty_like(flat)
    total = len(flat)
    steps = [(int(p), int(c), int(k), float(target[b]), float(target[b] / max(ref[b], 1e-12)))
             for b, ((p, c), k) in enumerate(zip(BONE_INDEX_PAIRS, _TYPES, strict=True))]  # fmt: skip
    chunk = min(CHUNK_FRAMES, max(total, 1))
    new_buf, v_buf, n_buf = np.empty((flat.shape[1], 3, chunk)), np.empty((3, chunk)), np.empty(chunk)
    for s in range(0, total, chunk):
        e = min(s + chunk, total)
        m = e - s
        src = np.ascontiguousarray(flat[s:e, :, :3].transpose(1, 2, 0))  # (11, 3, m)
        new, v, n = new_buf[:, :, :m], v_buf[:, :m], n_buf[:m]
        new[0] = src[0]  # the pelvis stays where it is
        for p, c, kind, length, ratio in steps:
            if kind == 2:  # zero length: the child sits on the parent
                new[c] = new[p]
                continue
            np.subtract(src[c], src[p], out=v)
            if kind == 0:  # fixed: unit direction times the body's length (a zero source bone stays zero)
                np.einsum("ij,ij->j", v, v, out=n)
                np.sqrt(n, out=n)
                np.maximum(n, 1e-12, out=n)
                np.divide(length, n, out=n)
                v *= n
            else:  # floating: the source length scaled by body / reference
                v *= ratio
            np.add(new[p], v, out=new[c])
        out[s:e, :, :3] = new.transpose(2, 0, 1)
        out[s:e, :, 3:] = flat[s:e, :, 3:]
    return out.reshape(*lead, *poses.shape[-2:])


def scale_bones_loop(poses: np.ndarray, target: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The same algorithm frame by frame in plain Python (benchmark baseline and test oracle)."""
    import math

    out = []
    for frame in np.asarray(poses, dtype=np.float64).tolist():
        new = [list(k) for k in frame]
        for b, bone in enumerate(BONES):
            p, c = int(BONE_INDEX_PAIRS[b][0]), int(BONE_INDEX_PAIRS[b][1])
            if bone.type is BoneType.ZERO:
                new[c][:3] = new[p][:3]
                continue
            v = [frame[c][i] - frame[p][i] for i in range(3)]
            n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            s = (
                target[b] / max(n, 1e-12)
                if bone.type is BoneType.FIXED
                else target[b] / max(reference[b], 1e-12)
            )
            new[c][:3] = [new[p][i] + v[i] * s for i in range(3)]
        out.append(new)
    return np.array(out)


def apply_body(poses: np.ndarray, body: Body) -> np.ndarray:
    """The clip on ``body``: unchanged for the human original, bone-scaled for a robot."""
    return np.array(poses, dtype=np.float64, copy=True) if body.is_human else scale_bones(poses, body.lengths)


def robot_body(name: str) -> Body:
    """A robot's :class:`Body` from ``lerobot_hube.robots.model.body_parameters`` (forward kinematics)."""
    from lerobot_hube.robots.model import body_parameters
    from lerobot_hube.robots.spec import load_spec

    params = body_parameters(name)
    return Body(name=name, lengths=lengths_array(params.bone_lengths), licence=load_spec(name).licence)


def resolve_bodies(spec: str | list[str], *, strict: bool | None = None) -> tuple[list[Body], dict[str, str]]:
    """Bodies from ``"all"`` (human + every robot with a spec) or a list/comma string of names.

    Returns the bodies and, for ``all``, the robots that could not be loaded (name -> reason); a
    robot named explicitly that fails to load raises (``strict`` overrides either default).
    """
    from lerobot_hube.robots.spec import robot_names

    names = [n.strip() for n in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [n for n in names if n]
    all_mode = names == ["all"]
    if all_mode:
        names = [HUMAN, *robot_names()]
    strict = (not all_mode) if strict is None else strict
    bodies, skipped = [], {}
    for n in dict.fromkeys(names):
        if n == HUMAN:
            bodies.append(Body(HUMAN, None))
            continue
        try:
            bodies.append(robot_body(n))
        except Exception as exc:
            if strict:
                raise
            skipped[n] = f"{type(exc).__name__}: {exc}"
    return bodies, skipped
