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

Everything is vectorised over frames (see :func:`scale_bones` for the block layout).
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


CHUNK_FRAMES = 1024  # frames per block: the block (1024 x 616 B) plus its work arrays (~0.5 MB) stay in L2

# Precomputed index arrays for the kernel. Bone vectors are needed for the fixed and floating bones
# only (a zero bone's child sits on its parent); they are stacked fixed first, then floating, so the
# per-frame norm is one contiguous (num_fixed, frames) computation.
_FIXED = np.flatnonzero(_TYPES == 0)
_FLOATING = np.flatnonzero(_TYPES == 1)
_VEC_BONES = np.concatenate((_FIXED, _FLOATING))
_VEC_PARENT = BONE_INDEX_PAIRS[_VEC_BONES, 0]
_VEC_CHILD = BONE_INDEX_PAIRS[_VEC_BONES, 1]
# The walk, parents first: (parent, child, row in the stacked vectors or -1 for a zero bone).
_VEC_ROW = {int(b): j for j, b in enumerate(_VEC_BONES)}
_WALK = tuple((int(p), int(c), _VEC_ROW.get(b, -1)) for b, (p, c) in enumerate(BONE_INDEX_PAIRS))


def _slice_runs(children: np.ndarray, parents: np.ndarray) -> tuple[tuple[slice, slice, slice], ...]:
    """Group the stacked bone vectors into runs whose child and parent keypoints step evenly.

    Each run ``(rows, child_keypoints, parent_keypoints)`` is one sliced subtraction
    ``vec[rows] = src[child_keypoints] - src[parent_keypoints]`` with no gather copies (a parent
    shared by the whole run is a length-1 slice that broadcasts).
    """
    runs, j, n = [], 0, len(children)
    while j < n:
        k, dc, dp = j + 1, 0, 0
        if k < n:
            dc, dp = int(children[k] - children[j]), int(parents[k] - parents[j])
            if dc > 0 and dp >= 0:
                while k < n and children[k] - children[k - 1] == dc and parents[k] - parents[k - 1] == dp:
                    k += 1
            else:
                k = j + 1
        c0, p0 = int(children[j]), int(parents[j])
        if k - j == 1:
            runs.append((slice(j, k), slice(c0, c0 + 1), slice(p0, p0 + 1)))
        else:
            c_sl = slice(c0, int(children[k - 1]) + 1, dc)
            p_sl = slice(p0, int(parents[k - 1]) + 1, dp) if dp > 0 else slice(p0, p0 + 1)
            runs.append((slice(j, k), c_sl, p_sl))
        j = k
    return tuple(runs)


_VEC_RUNS = _slice_runs(_VEC_CHILD, _VEC_PARENT)
_SCATTER = tuple((k, d) for k in range(1, len(BONE_INDEX_PAIRS) + 1) for d in range(3))


def scale_bones(
    poses: np.ndarray,
    target: np.ndarray,
    reference: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Bone-scale poses (..., 11, 7) to the body with bone lengths ``target`` (num_bones,) m.

    ``reference`` (num_bones,) is the source's floating-bone reference length (default: the median
    over the given frames). Orientations (``[..., 3:]``) are copied unchanged. ``out``: an optional
    C-contiguous float64 array of the poses' shape to write into (it may be ``poses`` itself).

    Vectorised over frames in cache-sized blocks. Per block: one contiguous copy of the block into
    ``out`` (it carries the orientations and the pelvis), one gather of its positions into a
    (keypoint, xyz, frame) work array, then every step is a contiguous operation over the block's
    frames: the bone vectors ``x_c - x_p`` of all non-zero bones in a few sliced subtractions, the
    fixed bones' factors ``L_body / |v|`` on a (num_fixed, frames) array, the floating bones'
    constant ratios, the walk ``x'_c = x'_p + s v`` bone by bone, and a scatter back.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[-2:] != (len(BONE_INDEX_PAIRS) + 1, 7):
        raise ValueError(f"poses must be (..., 11, 7), got {poses.shape}")
    target = np.asarray(target, dtype=np.float64)
    ref = reference_lengths(poses) if reference is None else np.asarray(reference, dtype=np.float64)
    if out is None:
        out = np.empty_like(poses, order="C")
    elif out.shape != poses.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(
            f"out must be a C-contiguous float64 array of shape {poses.shape}, got {out.dtype} {out.shape}"
        )
    flat = poses.reshape(-1, *poses.shape[-2:])
    dst = out.reshape(flat.shape)
    total = len(flat)
    nf = len(_FIXED)
    fixed_len = target[_FIXED][:, None, None]  # (num_fixed, 1, 1) m
    ratio = (target[_FLOATING] / np.maximum(ref[_FLOATING], 1e-12))[:, None, None]
    chunk = min(CHUNK_FRAMES, max(total, 1))
    nk = flat.shape[1]
    src_buf = np.empty((nk, 3, chunk))
    vec_buf, n_buf, t_buf = (
        np.empty((len(_VEC_BONES), 3, chunk)),
        np.empty((nf, 1, chunk)),
        np.empty((nf, 1, chunk)),
    )
    for s in range(0, total, chunk):
        e = min(s + chunk, total)
        m = e - s
        block = dst[s:e]
        np.copyto(block, flat[s:e])
        pos = block.transpose(1, 2, 0)[:, :3]  # (11, 3, m) view of the block (in cache now)
        src, vec = src_buf[:, :, :m], vec_buf[:, :, :m]
        n, t = n_buf[:, :, :m], t_buf[:, :, :m]
        np.copyto(src, pos)
        for rows, child, parent in _VEC_RUNS:
            np.subtract(src[child], src[parent], out=vec[rows])
        fixed = vec[:nf]  # fixed: unit direction times the body's length (a zero source bone stays zero)
        np.multiply(fixed[:, 0:1], fixed[:, 0:1], out=n)
        np.multiply(fixed[:, 1:2], fixed[:, 1:2], out=t)
        n += t
        np.multiply(fixed[:, 2:3], fixed[:, 2:3], out=t)
        n += t
        np.sqrt(n, out=n)
        np.maximum(n, 1e-12, out=n)
        np.divide(fixed_len, n, out=n)
        fixed *= n
        vec[nf:] *= ratio  # floating: the source length scaled by body / reference
        # The walk overwrites src in place: every bone vector was taken from the source already.
        for p, c, row in _WALK:
            if row < 0:  # zero length: the child sits on the parent
                src[c] = src[p]
            else:
                np.add(src[p], vec[row], out=src[c])
        # Scatter back row by row: a 1-D copy per (keypoint, axis) keeps numpy's inner loop along the
        # frames; one (10, 3, m) assignment would loop over the 3-element xyz axis (~2x slower here).
        for k, d in _SCATTER:  # the pelvis (k = 0) stays where it is
            pos[k, d] = src[k, d]
    return out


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
