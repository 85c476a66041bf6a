"""Readers for the motion data users bring: HumanML3D, KIT-ML, BVH, C3D, AMASS, Motion-X.

Each reader turns source files into :class:`~lerobot_hube.datasets_cfg.clips.Clip` objects with
11 HPose keypoint poses per frame at the source rate, in HPose world axes (z up, metres). Positions-
only sources get their segment frames from :func:`frames.keypoints_from_joint_positions`
(Gram-Schmidt; upper-arm twist of a straight arm, head yaw and forearm pronation are not visible).

Bad input fails with :class:`DatasetError` naming the file and the reason. NaN gaps (lost markers
or joints) up to ``max_gap_s`` (recipe, default 0.25 s) are filled by linear interpolation; a longer
gap cuts the clip there, pieces shorter than 0.5 s are dropped, and every cut or drop is reported in
:data:`LAST_REPORT` (and by the build summary).
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from lerobot_hube.datasets_cfg import frames as fr
from lerobot_hube.datasets_cfg.clips import Clip, DatasetError

LAST_REPORT: list[str] = []  # clips dropped by the last load (name: reason)

# HumanML3D: y up, the body faces +z, so x points to the body's left: x' = z, y' = x, z' = y.
HUMANML3D_TO_HPOSE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# SMPL-22 joint indices (left first) and KIT-21 indices, by the joint names frames.py takes.
SMPL22 = {
    "pelvis": 0, "l_hip": 1, "r_hip": 2, "spine": 9, "neck": 12, "head": 15,
    "l_shoulder": 16, "r_shoulder": 17, "l_elbow": 18, "r_elbow": 19, "l_wrist": 20, "r_wrist": 21,
}  # fmt: skip
KIT21 = {
    "pelvis": 0, "spine": 2, "neck": 3, "head": 4, "r_shoulder": 5, "r_elbow": 6, "r_wrist": 7,
    "l_shoulder": 8, "l_elbow": 9, "l_wrist": 10, "r_hip": 11, "l_hip": 16,
}  # fmt: skip


def fill_nan_gaps(x: np.ndarray, max_gap: int) -> tuple[np.ndarray, int]:
    """Linearly fill NaN runs (over axis 0) of at most ``max_gap`` frames; return (filled, longest gap).

    A run touching either end is extended from the nearest valid frame (hold). ``longest`` is the
    longest NaN run found, so callers can drop a clip whose gap was too long to fill.
    """
    x = np.array(x, dtype=np.float64, copy=True)
    flat = x.reshape(len(x), -1)
    longest = 0
    t = np.arange(len(x))
    for j in range(flat.shape[1]):
        bad = ~np.isfinite(flat[:, j])
        if not bad.any():
            continue
        if bad.all():
            return x, len(x)
        runs = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
        longest = max(longest, int(np.max(runs[1::2] - runs[::2])))
        flat[bad, j] = np.interp(t[bad], t[~bad], flat[~bad, j])
    return flat.reshape(x.shape), longest


MIN_SPAN_S = 0.5  # shorter gap-free pieces of a clip are dropped


def _long_gap_frames(joints: np.ndarray, max_gap: int) -> np.ndarray:
    """Frames (T,) that lie in a NaN run longer than ``max_gap`` of any joint coordinate."""
    bad = ~np.isfinite(joints.reshape(len(joints), -1))
    out = np.zeros(len(joints), dtype=bool)
    for j in np.flatnonzero(bad.any(axis=0)):
        runs = np.flatnonzero(np.diff(np.concatenate(([0], bad[:, j].astype(np.int8), [0]))))
        for start, stop in zip(runs[::2], runs[1::2], strict=True):
            if stop - start > max_gap:
                out[start:stop] = True
    return out


def _joints_to_clips(
    joints: np.ndarray,
    index: dict[str, int],
    basis: np.ndarray,
    fps: float,
    name: str,
    max_gap_s: float,
    clip_id: str,
    **clip_kw,
) -> list[Clip]:
    """Clips from joint positions (T, J, 3): NaN gaps up to ``max_gap_s`` are filled linearly; a longer
    gap cuts the clip, and the pieces between cuts of at least ``MIN_SPAN_S`` become clips ``<id>@<k>``
    (the whole clip keeps its id when nothing is cut). Everything dropped is reported."""
    max_gap = max(1, round(max_gap_s * fps))
    cut = _long_gap_frames(joints, max_gap)
    runs = np.flatnonzero(np.diff(np.concatenate(([0], (~cut).astype(np.int8), [0]))))
    spans = list(zip(runs[::2], runs[1::2], strict=True))
    out = []
    for k, (start, stop) in enumerate(spans):
        if stop - start < (max(2, MIN_SPAN_S * fps) if cut.any() else 2):
            LAST_REPORT.append(
                f"{name}: dropped frames {start}-{stop} (shorter than {MIN_SPAN_S} s between long NaN gaps)"
            )
            continue
        filled, _ = fill_nan_gaps(joints[start:stop], max_gap)
        pts = fr.change_basis_points(filled, basis)
        poses = fr.keypoints_from_joint_positions({j: pts[:, i] for j, i in index.items()})
        cid = clip_id if len(spans) == 1 and start == 0 and stop == len(joints) else f"{clip_id}@{k}"
        out.append(
            Clip(clip_id=cid, poses=poses, fps=fps, extra={"frames": [int(start), int(stop)]}, **clip_kw)
        )
    if cut.any():
        LAST_REPORT.append(
            f"{name}: {int(cut.sum())} frames in NaN gaps longer than {max_gap_s} s cut out, {len(out)} piece(s) kept"
        )
    return out


# ------------------------------------------------------------------------------------------------
# HumanML3D / KIT-ML
# ------------------------------------------------------------------------------------------------


def _read_split_ids(folder: Path) -> dict[str, str]:
    split_of = {}
    for split in ("train", "val", "test"):
        f = folder / f"{split}.txt"
        if f.is_file():
            for line in f.read_text().split():
                split_of[line.strip()] = split
    return split_of


def parse_text_file(path: Path) -> list[tuple[str, float, float]]:
    """HumanML3D ``texts/<id>.txt``: lines ``caption#tokens#start#end`` (``0.0#0.0`` = whole clip)."""
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split("#")
        if len(parts) < 4:
            raise DatasetError(
                f"{path.name} line {n}: expected 'caption#tokens#start#end', got {line[:80]!r}"
            )
        try:
            start, end = float(parts[2]), float(parts[3])
        except ValueError as exc:
            raise DatasetError(
                f"{path.name} line {n}: start/end must be numbers, got {parts[2]!r}, {parts[3]!r}"
            ) from exc
        caption = parts[0].strip()
        if caption and caption[-1] not in ".!?":
            caption += "."
        out.append(
            (
                caption[:1].upper() + caption[1:],
                0.0 if np.isnan(start) else start,
                0.0 if np.isnan(end) else end,
            )
        )
    return out


def load_humanml3d(
    folder: Path, kit: bool = False, max_gap_s: float = 0.25, limit: int | None = None
) -> list[Clip]:
    """HumanML3D (``(T, 22, 3)`` m, 20 fps) or KIT-ML (``(T, 21, 3)`` mm, 12.5 fps) in the HumanML3D layout."""
    joints_dir = folder / "new_joints"
    if not joints_dir.is_dir():
        raise DatasetError(
            f"{folder}: no new_joints/ folder; expected the HumanML3D layout (new_joints/, texts/, train.txt ...)"
        )
    n_joints, index, fps, scale = (21, KIT21, 12.5, 1e-3) if kit else (22, SMPL22, 20.0, 1.0)
    name = "kit-ml" if kit else "humanml3d"
    split_of = _read_split_ids(folder)
    clips = []
    files = sorted(joints_dir.glob("*.npy"))[:limit]
    for f in files:
        cid = f.stem
        try:
            arr = np.load(f, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise DatasetError(f"{f.name}: not a readable .npy array ({exc})") from exc
        if arr.ndim != 3 or arr.shape[1:] != (n_joints, 3):
            raise DatasetError(
                f"{f.name}: expected joints of shape (T, {n_joints}, 3) for {name}, got {arr.shape}"
            )
        text_file = folder / "texts" / f"{cid}.txt"
        texts = parse_text_file(text_file) if text_file.is_file() else []
        whole = tuple(t for t, s, e in texts if s == 0.0 and e == 0.0)
        pieces = [(cid, 0, len(arr), whole)]
        for k, (t, s, e) in enumerate(texts):
            if not (s == 0.0 and e == 0.0):
                pieces.append((f"{cid}#{k}", int(s * fps), min(int(e * fps), len(arr)), (t,)))
        for pid, a, b, sentences in pieces:
            if b - a < 2:
                LAST_REPORT.append(f"{name}/{pid}: dropped, fewer than 2 frames")
                continue
            label = sentences[0].rstrip(".") if sentences else cid
            clips += _joints_to_clips(
                arr[a:b] * scale, index, HUMANML3D_TO_HPOSE, fps, f"{name}/{pid}", max_gap_s,
                clip_id=f"{name}/{pid}", source=name, base_label=label, sentences=sentences,
                licence="HumanML3D terms (AMASS, non-commercial)" if not kit else "KIT-ML terms",
                split=split_of.get(cid, split_of.get(cid.lstrip("M"), "train")), source_clip=cid,
            )  # fmt: skip
    if not clips:
        raise DatasetError(f"{folder}: no usable clip in new_joints/ ({len(files)} files)")
    return clips


# ------------------------------------------------------------------------------------------------
# BVH
# ------------------------------------------------------------------------------------------------

# Source axes -> HPose axes, by (up, forward) axis of the source. y up + x forward means z points
# right (DeepMimic, many Vicon setups); y up + z forward means x points left (most BVH, HumanML3D).
AXES = {("y", "x"): fr.Y_UP_TO_Z_UP, ("y", "z"): HUMANML3D_TO_HPOSE, ("z", "x"): np.eye(3)}


def source_basis(up: str, forward: str) -> np.ndarray:
    try:
        return AXES[(up, forward)]
    except KeyError:
        raise DatasetError(
            f"unsupported source axes up={up!r}, forward={forward!r}; use one of {sorted(AXES)}"
        ) from None


def _euler_matrix(order: str, angles_deg: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) for intrinsic rotations in channel order (BVH: R = R1 R2 R3)."""
    out = np.broadcast_to(np.eye(3), (len(angles_deg), 3, 3)).copy()
    for axis, a in zip(order, np.deg2rad(angles_deg).T, strict=True):
        c, s = np.cos(a), np.sin(a)
        r = np.zeros((len(a), 3, 3))
        i = "XYZ".index(axis)
        j, k = (i + 1) % 3, (i + 2) % 3
        r[:, i, i] = 1.0
        r[:, j, j], r[:, j, k], r[:, k, j], r[:, k, k] = c, -s, s, c
        out = out @ r
    return out


def read_bvh(path: Path) -> tuple[dict[str, np.ndarray], float]:
    """Global joint positions (name -> (T, 3), file units) and the frame rate of a BVH file."""
    text = path.read_text(errors="replace")
    if "HIERARCHY" not in text or "MOTION" not in text:
        raise DatasetError(f"{path.name}: not a BVH file (no HIERARCHY/MOTION sections)")
    head, motion = text.split("MOTION", 1)
    tokens = head.split()
    joints: list[dict] = []
    stack: list[int] = []
    i = 0
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                joints.append(
                    {
                        "name": tokens[i + 1],
                        "parent": stack[-1] if stack else -1,
                        "channels": [],
                        "offset": np.zeros(3),
                    }
                )
                i += 2
            elif tok == "End":
                joints.append(
                    {
                        "name": f"{joints[stack[-1]]['name']}_end",
                        "parent": stack[-1],
                        "channels": [],
                        "offset": np.zeros(3),
                    }
                )
                i += 2
            elif tok == "{":
                stack.append(len(joints) - 1)
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                joints[stack[-1]]["offset"] = np.array([float(v) for v in tokens[i + 1 : i + 4]])
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                joints[stack[-1]]["channels"] = tokens[i + 2 : i + 2 + n]
                i += 2 + n
            else:
                i += 1
        m = re.search(r"Frames:\s*(\d+)\s*Frame Time:\s*([0-9.eE+-]+)", motion)
        if not m:
            raise ValueError("no 'Frames:' / 'Frame Time:' header")
        n_frames, dt = int(m.group(1)), float(m.group(2))
        values = np.array(motion[m.end() :].split(), dtype=np.float64)
    except (ValueError, IndexError) as exc:
        raise DatasetError(f"{path.name}: malformed BVH ({exc})") from exc
    n_ch = sum(len(j["channels"]) for j in joints)
    if n_ch == 0 or values.size != n_frames * n_ch:
        raise DatasetError(
            f"{path.name}: MOTION has {values.size} numbers, expected {n_frames} frames x {n_ch} channels"
        )
    data = values.reshape(n_frames, n_ch)
    col = 0
    glob_r: list[np.ndarray] = []
    glob_p: dict[str, np.ndarray] = {}
    pos_list: list[np.ndarray] = []
    for j in joints:
        ch = j["channels"]
        block = data[:, col : col + len(ch)]
        col += len(ch)
        rot_idx = [k for k, c in enumerate(ch) if c.lower().endswith("rotation")]
        pos_idx = [k for k, c in enumerate(ch) if c.lower().endswith("position")]
        local_r = (
            _euler_matrix("".join(ch[k][0].upper() for k in rot_idx), block[:, rot_idx])
            if rot_idx
            else np.broadcast_to(np.eye(3), (n_frames, 3, 3))
        )
        local_p = np.broadcast_to(j["offset"], (n_frames, 3)).copy()
        if len(pos_idx) == 3:
            local_p = local_p + block[:, pos_idx]
        if j["parent"] < 0:
            r, p = local_r, local_p
        else:
            pr, pp = glob_r[j["parent"]], pos_list[j["parent"]]
            r = pr @ local_r
            p = pp + np.einsum("tij,tj->ti", pr, local_p)
        glob_r.append(r)
        pos_list.append(p)
        glob_p[j["name"]] = p
    return glob_p, 1.0 / dt


def _source_files(folder: Path, suffix: str) -> list[Path]:
    """``folder`` itself if it is a file, else its ``*suffix`` files sorted; an error if there are none."""
    paths = [folder] if folder.is_file() else sorted(folder.glob(f"*{suffix}"))
    if not paths:
        raise DatasetError(f"{folder}: no {suffix} file")
    return paths


def load_bvh(
    folder: Path,
    joint_map: dict[str, str],
    scale: float = 1.0,
    up: str = "y",
    max_gap_s: float = 0.25,
    label: str | None = None,
    forward: str = "z",
) -> list[Clip]:
    """BVH files in ``folder`` (or one file): ``joint_map`` maps the joint names of
    :func:`frames.keypoints_from_joint_positions` (pelvis, l_hip, ... r_wrist; optional spine,
    l_hand_tip, r_hand_tip) to BVH joint names; ``scale`` converts file units to metres."""
    paths = _source_files(folder, ".bvh")
    basis = source_basis(up, forward)
    clips = []
    for p in paths:
        pos, fps = read_bvh(p)
        missing = [f"{k} -> {v}" for k, v in joint_map.items() if v not in pos]
        if missing:
            raise DatasetError(
                f"{p.name}: joints of the recipe's joint map not in the file: {missing}; the file has {sorted(pos)}"
            )
        names = list(joint_map)
        arr = np.stack([pos[joint_map[k]] for k in names], axis=1) * scale
        clips += _joints_to_clips(
            arr, {k: i for i, k in enumerate(names)}, basis, fps, f"bvh/{p.stem}", max_gap_s,
            clip_id=f"bvh/{p.stem}", source="bvh", base_label=label or p.stem.replace("_", " "), licence="user data",
            source_clip=p.name,
        )  # fmt: skip
    return clips


# ------------------------------------------------------------------------------------------------
# C3D
# ------------------------------------------------------------------------------------------------


def read_c3d(path: Path) -> tuple[list[str], np.ndarray, float]:
    """Marker labels, positions (T, M, 3) in metres with NaN for missing samples, and the rate."""
    import warnings

    import c3d

    try:
        with open(path, "rb") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = c3d.Reader(fh)
            labels = [lab.strip().split(":")[-1] for lab in reader.point_labels]
            frames = [p.copy() for _, p, _ in reader.read_frames()]
            units = reader.get("POINT:UNITS").string_value.strip() if reader.get("POINT:UNITS") else "mm"
            rate = float(reader.point_rate)
    except (ValueError, OSError, EOFError, AssertionError, KeyError, struct.error) as exc:
        raise DatasetError(f"{path.name}: not a readable C3D file ({type(exc).__name__}: {exc})") from exc
    if not frames:
        raise DatasetError(f"{path.name}: C3D file has no frames")
    arr = np.array(frames)
    pts = arr[:, :, :3].astype(np.float64)
    pts[arr[:, :, 3] < 0] = np.nan  # residual < 0: marker not seen
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(units, None)
    if scale is None:
        raise DatasetError(f"{path.name}: unknown POINT:UNITS {units!r} (expected mm, cm or m)")
    return labels, pts * scale, rate


def load_c3d(
    folder: Path,
    marker_map: dict[str, list[str]],
    up: str = "z",
    max_gap_s: float = 0.25,
    label: str | None = None,
    forward: str = "x",
) -> list[Clip]:
    """C3D files: ``marker_map`` maps joint names (as in :func:`load_bvh`) to marker lists whose mean
    is the joint centre (e.g. ``l_elbow = ["LELB", "LIEL"]``)."""
    paths = _source_files(folder, ".c3d")
    basis = source_basis(up, forward)
    clips = []
    for p in paths:
        labels, pts, rate = read_c3d(p)
        missing = sorted({m for ms in marker_map.values() for m in ms if m not in labels})
        if missing:
            raise DatasetError(f"{p.name}: markers of the recipe's marker map not in the file: {missing}")
        names = list(marker_map)
        arr = np.stack(
            [np.mean([pts[:, labels.index(m)] for m in marker_map[k]], axis=0) for k in names], axis=1
        )
        clips += _joints_to_clips(
            arr, {k: i for i, k in enumerate(names)}, basis, rate, f"c3d/{p.stem}", max_gap_s,
            clip_id=f"c3d/{p.stem}", source="c3d", base_label=label or p.stem.replace("_", " "), licence="user data",
            source_clip=p.name,
        )  # fmt: skip
    return clips


# ------------------------------------------------------------------------------------------------
# AMASS / Motion-X (SMPL family; joints need the user's body model files through `smplx`)
# ------------------------------------------------------------------------------------------------


def read_amass_npz(path: Path) -> dict[str, np.ndarray]:
    """Check and return the arrays of an AMASS npz (``poses`` (T,156) SMPL+H or (T,165) SMPL-X, ``trans``, rate)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (ValueError, OSError) as exc:
        raise DatasetError(f"{path.name}: not a readable npz ({exc})") from exc
    if "poses" not in data or "trans" not in data:
        raise DatasetError(
            f"{path.name}: not an AMASS file: needs 'poses' and 'trans' arrays, has {sorted(data)}"
        )
    if data["poses"].ndim != 2 or data["poses"].shape[1] not in (156, 165):
        raise DatasetError(
            f"{path.name}: 'poses' must be (T, 156) SMPL+H or (T, 165) SMPL-X, got {data['poses'].shape}"
        )
    if "mocap_framerate" not in data and "mocap_frame_rate" not in data:
        raise DatasetError(f"{path.name}: no 'mocap_framerate' / 'mocap_frame_rate' in the file")
    return data


def read_motionx(path: Path) -> np.ndarray:
    """Motion-X SMPL-X parameters (T, 322): root 0:3, body 3:66, hands 66:156, jaw, face, trans 309:312, betas 312:322."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise DatasetError(f"{path.name}: not a readable .npy ({exc})") from exc
    if arr.ndim != 2 or arr.shape[1] != 322:
        raise DatasetError(f"{path.name}: Motion-X motions are (T, 322) SMPL-X parameters, got {arr.shape}")
    return arr


def _smplx_joints(
    body_models: Path, model_type: str, gender: str, root_orient, body_pose, trans, betas
) -> np.ndarray:
    """First 22 SMPL joints (T, 22, 3) through the user's body model files (optional `smplx` extra)."""
    try:
        import smplx
        import torch
    except ImportError as exc:
        raise DatasetError(
            "AMASS / Motion-X need the optional `smplx` package: `uv pip install 'lerobot_policy_hube[smplx]'`"
        ) from exc
    if not body_models or not Path(body_models).is_dir():
        raise DatasetError(
            f"body model folder {body_models!s} not found: set `body_models` in the recipe's [[source]] (folder with smplh/ or smplx/)"
        )
    t = len(body_pose)
    model = smplx.create(
        str(body_models),
        model_type=model_type,
        gender=gender,
        num_betas=len(betas),
        batch_size=t,
        use_pca=False,
    )
    f = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    out = model(
        global_orient=f(root_orient),
        body_pose=f(body_pose),
        transl=f(trans),
        betas=f(np.broadcast_to(betas, (t, len(betas)))),
    )
    return out.joints.detach().numpy()[:, :22].astype(np.float64)


def load_amass(folder: Path, body_models: Path, max_gap_s: float = 0.25) -> list[Clip]:
    paths = sorted(folder.rglob("*.npz")) if folder.is_dir() else [folder]
    clips = []
    for p in paths:
        d = read_amass_npz(p)
        fps = float(d.get("mocap_framerate", d.get("mocap_frame_rate")))
        model_type = "smplh" if d["poses"].shape[1] == 156 else "smplx"
        gender = str(d.get("gender", "neutral")).strip("b'") or "neutral"
        joints = _smplx_joints(
            body_models,
            model_type,
            gender,
            d["poses"][:, :3],
            d["poses"][:, 3:66],
            d["trans"],
            d.get("betas", np.zeros(10))[:10],
        )
        clips += _joints_to_clips(
            joints, SMPL22, np.eye(3), fps, f"amass/{p.stem}", max_gap_s,  # AMASS is z up already
            clip_id=f"amass/{p.stem}", source="amass", base_label=p.stem.replace("_", " "), licence="AMASS (non-commercial)",
            source_clip=p.name,
        )  # fmt: skip
    return clips


def load_motionx(folder: Path, body_models: Path, max_gap_s: float = 0.25) -> list[Clip]:
    paths = (
        sorted((folder / "motion_data").rglob("*.npy"))
        if (folder / "motion_data").is_dir()
        else sorted(folder.rglob("*.npy"))
    )
    clips = []
    for p in paths:
        m = read_motionx(p)
        text_file = next(iter(folder.rglob(f"{p.stem}.txt")), None)
        sentences = (
            tuple(s.strip() for s in text_file.read_text().splitlines() if s.strip()) if text_file else ()
        )
        joints = _smplx_joints(
            body_models, "smplx", "neutral", m[:, 0:3], m[:, 3:66], m[:, 309:312], m[0, 312:322]
        )
        clips += _joints_to_clips(
            joints, SMPL22, HUMANML3D_TO_HPOSE, 30.0, f"motion-x/{p.stem}", max_gap_s,  # Motion-X is y up
            clip_id=f"motion-x/{p.stem}", source="motion-x", base_label=sentences[0] if sentences else p.stem,
            sentences=sentences, licence="Motion-X (non-commercial)", source_clip=p.name,
        )  # fmt: skip
    return clips


def load(kind: str, path: Path, src: dict) -> list[Clip]:
    """Dispatch a recipe ``[[source]]`` of type ``kind`` to its reader."""
    LAST_REPORT.clear()
    if not path.exists():
        raise DatasetError(f"source folder {path} does not exist")
    gap = float(src.get("max_gap_s", 0.25))
    if kind in ("humanml3d", "kit-ml"):
        return load_humanml3d(path, kit=kind == "kit-ml", max_gap_s=gap, limit=src.get("limit"))
    if kind == "bvh":
        return load_bvh(
            path,
            dict(src["joint_map"]),
            float(src.get("scale", 1.0)),
            src.get("up", "y"),
            gap,
            src.get("label"),
            src.get("forward", "z"),
        )
    if kind == "c3d":
        mm = {k: ([v] if isinstance(v, str) else list(v)) for k, v in src["marker_map"].items()}
        return load_c3d(path, mm, src.get("up", "z"), gap, src.get("label"), src.get("forward", "x"))
    if kind == "amass":
        return load_amass(path, Path(src.get("body_models", "")), gap)
    if kind == "motion-x":
        return load_motionx(path, Path(src.get("body_models", "")), gap)
    raise DatasetError(
        f"unknown source type {kind!r}; use hpose-mini, humanml3d, kit-ml, bvh, c3d, amass or motion-x"
    )
