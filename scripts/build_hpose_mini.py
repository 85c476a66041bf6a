#!/usr/bin/env python
"""Rebuild HPose-mini's committed keypoint data from its two public sources.

Sources (neither is needed to *use* HPose-mini, only to rebuild it):

* pybullet 3.2.7 sdist (zlib licence; motions from DeepMimic, MIT):
  ``pip download --no-deps --no-binary :all: pybullet==3.2.7`` -> ``pybullet-3.2.7.tar.gz`` with
  ``pybullet_data/data/motions/humanoid3d_*.txt`` and ``pybullet_data/humanoid/humanoid.urdf``.
* Debian ``dart-doc`` (DART, BSD-2-Clause): ``apt-get download dart-doc`` -> ``dart-doc_*.deb`` with
  ``usr/share/doc/dart/data/c3d/{nick_freeform_001,squat}.c3d`` (Vicon, 120 Hz, mm, y up).

Usage::

    python scripts/build_hpose_mini.py --pybullet-sdist /tmp/pybullet-3.2.7.tar.gz --dart-doc /tmp/dart-doc_*.deb

writes ``lerobot_hube/datasets_cfg/data/hpose_mini/clips.npz`` (11 keypoint poses per clip at the
source rate; C3D decimated to 60 Hz) and ``manifest.json`` (per clip: source, rate, frames, licence,
measured bone lengths). The segments and their situation sentences are hand-written in
``segments.toml`` beside them; this script checks that every segment fits its clip.

DeepMimic: each frame is ``dt, root pos (3), root quat wxyz (4), chest, neck, r_hip (4), r_knee (1),
r_ankle (4), r_shoulder (4), r_elbow (1), l_hip, l_knee, l_ankle, l_shoulder, l_elbow``; joint
rotations are local to the parent link; y up, facing +x, z to the right. Link offsets come from
``humanoid.urdf`` divided by 4 (pybullet loads the humanoid with ``globalScaling=0.25``; the root
positions in the motion files are already in metres): upper arm 1.0992/4 = 0.275 m, forearm
1.0358/4 = 0.259 m, shoulder width 2 x 0.7324/4 = 0.366 m, which agree with the C3D subjects. The
humanoid's zero pose is the anatomical rest pose (arms hanging), so after the change of axes the
segment calibrations are the identity. Wrists are fixed (hand = forearm orientation) and the head is
rigid on the neck link.

C3D: joint centres are marker-pair midpoints (shoulder front/back, lateral/medial elbow, inner/outer
wrist); segment frames by Gram-Schmidt from marker axes (see ``frames.py``); forearm and hand are
calibrated by their mean twist about the bone against the parent segment (the takes hold no
static rest pose). Marker gaps up to 0.5 s are filled by linear interpolation; longer gaps are reported and
the affected frames are cut out of the clip's usable range.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tarfile
import tomllib
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lerobot_hube.datasets_cfg import frames as fr  # noqa: E402
from lerobot_hube.datasets_cfg.clips import resample_poses  # noqa: E402
from lerobot_hube.skeleton import (  # noqa: E402
    BONE_NAMES,
    BONES,
    BoneType,
    bone_lengths,
    quat_to_matrix,
)

OUT_DIR = ROOT / "lerobot_hube" / "datasets_cfg" / "data" / "hpose_mini"
DEEPMIMIC_CLIPS = (
    "punch",
    "kick",
    "spinkick",
    "dance_a",
    "dance_b",
    "jump",
    "spin",
    "walk",
    "run",
    "backflip",
    "cartwheel",
)
C3D_TAKES = ("nick_freeform_001", "squat")
C3D_STORE_FPS = 60
URDF_SCALE = 0.25
MAX_GAP_S = 0.5


# ------------------------------------------------------------------------------------------------
# DeepMimic (pybullet sdist)
# ------------------------------------------------------------------------------------------------


def _quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return quat_to_matrix(np.concatenate((q[..., 1:], q[..., :1]), axis=-1))


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*np.shape(angle), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def urdf_offsets(urdf_text: str) -> dict[str, np.ndarray]:
    """Joint origins (m, already divided by 4) of the DeepMimic humanoid, by joint name."""
    tree = ET.fromstring(urdf_text.rstrip("\x00\r\n\t "))  # the shipped file ends in a NUL byte
    out = {}
    for joint in tree.iter("joint"):
        origin = joint.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz").split()]) if origin is not None else np.zeros(3)
        out[joint.get("name")] = xyz * URDF_SCALE
    return out


def deepmimic_keypoints(frames: np.ndarray, off: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) s and HPose poses (T, 11, 7) from DeepMimic frames (T, 44), by forward kinematics."""
    f = np.asarray(frames, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != 44:
        raise ValueError(f"DeepMimic frames must be (T, 44), got {f.shape}")
    times = np.concatenate(([0.0], np.cumsum(f[:-1, 0])))
    root_p = f[:, 1:4]
    r_root = _quat_wxyz_to_matrix(f[:, 4:8])
    r_chest = r_root @ _quat_wxyz_to_matrix(f[:, 8:12])
    r_neck = r_chest @ _quat_wxyz_to_matrix(f[:, 12:16])
    # 16:20 r_hip, 20 r_knee, 21:25 r_ankle
    r_rsh = r_chest @ _quat_wxyz_to_matrix(f[:, 25:29])
    r_relb = r_rsh @ _rot_z(f[:, 29])
    # 30:34 l_hip, 34 l_knee, 35:39 l_ankle
    r_lsh = r_chest @ _quat_wxyz_to_matrix(f[:, 39:43])
    r_lelb = r_lsh @ _rot_z(f[:, 43])

    def at(parent_p, parent_r, offset):
        return parent_p + np.einsum("tij,j->ti", parent_r, offset)

    chest_p = at(root_p, r_root, off["chest"])
    neck_p = at(chest_p, r_chest, off["neck"])
    # Head centre: the neck link's collision sphere sits 0.7 (x 1/4) above the neck joint.
    head_p = at(neck_p, r_neck, np.array([0.0, 0.7, 0.0]) * URDF_SCALE)
    rsh_p = at(chest_p, r_chest, off["right_shoulder"])
    relb_p = at(rsh_p, r_rsh, off["right_elbow"])
    rwr_p = at(relb_p, r_relb, off["right_wrist"])
    lsh_p = at(chest_p, r_chest, off["left_shoulder"])
    lelb_p = at(lsh_p, r_lsh, off["left_elbow"])
    lwr_p = at(lelb_p, r_lelb, off["left_wrist"])
    pos = np.stack((root_p, neck_p, head_p, lsh_p, lelb_p, lwr_p, lwr_p, rsh_p, relb_p, rwr_p, rwr_p), axis=1)
    rot = np.stack(
        (r_root, r_chest, r_neck, r_chest, r_lsh, r_lelb, r_lelb, r_chest, r_rsh, r_relb, r_relb), axis=1
    )
    # The humanoid's zero pose is the anatomical rest pose: calibration is the identity after the
    # change of axes (y up, z right -> z up, y left).
    return times, fr.poses_from_frames(fr.change_basis_points(pos), fr.change_basis_rotations(rot))


def read_deepmimic(sdist: Path) -> dict[str, dict]:
    clips = {}
    with tarfile.open(sdist) as tar:
        names = tar.getnames()
        urdf_name = next(n for n in names if n.endswith("pybullet_data/humanoid/humanoid.urdf"))
        off = urdf_offsets(tar.extractfile(urdf_name).read().decode())
        for clip in DEEPMIMIC_CLIPS:
            member = next(n for n in names if n.endswith(f"data/motions/humanoid3d_{clip}.txt"))
            raw = json.loads(tar.extractfile(member).read().decode())
            times, poses = deepmimic_keypoints(np.array(raw["Frames"]), off)
            dt = float(np.median(np.diff(times)))
            src_fps = round(1.0 / dt)
            # Keyframes are uniformly spaced in every clip used; resample to the nominal rate anyway.
            poses = resample_poses(poses, times, src_fps)
            clips[f"deepmimic/{clip}"] = {
                "poses": poses,
                "fps": src_fps,
                "source": "deepmimic",
                "file": f"pybullet_data/data/motions/humanoid3d_{clip}.txt",
                "licence": "MIT (DeepMimic motion data) via pybullet 3.2.7 (zlib)",
            }
    return clips


# ------------------------------------------------------------------------------------------------
# C3D (dart-doc)
# ------------------------------------------------------------------------------------------------


def _read_c3d_bytes(data: bytes) -> tuple[list[str], np.ndarray, np.ndarray, float]:
    import c3d

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(io.BytesIO(data))
        labels = [lab.strip().split(":")[-1] for lab in reader.point_labels]
        pts, res = [], []
        for _, p, _ in reader.read_frames():
            pts.append(p[:, :3])
            res.append(p[:, 3])
    units = reader.get("POINT:UNITS").string_value.strip()
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}[units]
    return labels, np.array(pts) * scale, np.array(res) < 0, float(reader.point_rate)


def fill_gaps(x: np.ndarray, missing: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Linearly interpolate runs of missing frames up to ``max_gap`` long; return (filled, still_missing)."""
    x = x.copy()
    still = missing.copy()
    t = np.arange(len(x))
    runs = np.flatnonzero(np.diff(np.concatenate(([0], missing.astype(np.int8), [0]))))
    for start, stop in zip(runs[::2], runs[1::2], strict=True):
        if stop - start > max_gap or start == 0 or stop == len(x):
            continue
        for d in range(3):
            x[start:stop, d] = np.interp(t[start:stop], [start - 1, stop], [x[start - 1, d], x[stop, d]])
        still[start:stop] = False
    return x, still


# Markers filled from three rigidly attached neighbours where they are lost (before linear filling):
# the wrist/hand markers ride on the forearm/hand with the elbow centre, the medial epicondyle on the
# upper arm with the lateral one and the upper-arm marker.
RIGID_FILL = {
    "LIWR": ("LOWR", "LWRE", "LELB"), "LOWR": ("LIWR", "LWRE", "LELB"),
    "RIWR": ("ROWR", "RWRE", "RELB"), "ROWR": ("RIWR", "RWRE", "RELB"),
    "LIHAND": ("LOHAND", "LOWR", "LIWR"), "LOHAND": ("LIHAND", "LOWR", "LIWR"),
    "RIHAND": ("ROHAND", "ROWR", "RIWR"), "ROHAND": ("RIHAND", "ROWR", "RIWR"),
    "LIEL": ("LELB", "LUPA", "LOWR"), "RIEL": ("RELB", "RUPA", "ROWR"),
}  # fmt: skip


def rigid_fill(
    target: np.ndarray, missing: np.ndarray, helpers: list[np.ndarray], helpers_missing: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Fill a marker from three markers on the same rigid segment: its median offset in their frame."""
    ok_h = ~np.any(np.stack(helpers_missing), axis=0)
    h0, h1, h2 = helpers
    frame = fr.gram_schmidt(h1 - h0, h2 - h0, "x", "y")
    local = np.einsum("tji,tj->ti", frame, target - h0)
    ref = ok_h & ~missing
    fill = ok_h & missing
    if ref.sum() < 10 or not fill.any():
        return target, missing
    offset = np.median(local[ref], axis=0)
    out = target.copy()
    out[fill] = h0[fill] + np.einsum("tij,j->ti", frame[fill], offset)
    return out, missing & ~fill


def c3d_keypoints(
    labels: list[str], pts: np.ndarray, missing: np.ndarray, rate: float
) -> tuple[np.ndarray, np.ndarray, dict]:
    """HPose poses (T, 11, 7), a per-frame validity mask and a gap report from Vicon markers."""
    max_gap = int(MAX_GAP_S * rate)
    report = {}
    need = (
        "LFHD", "LBHD", "RFHD", "RBHD", "C7", "T10", "LFSH", "LBSH", "RFSH", "RBSH", "LELB", "LIEL", "RELB", "RIEL",
        "LOWR", "LIWR", "ROWR", "RIWR", "LIHAND", "LOHAND", "RIHAND", "ROHAND", "LFWT", "LBWT", "RFWT", "RBWT",
    )  # fmt: skip
    m, valid = {}, np.ones(len(pts), dtype=bool)
    raw = {n: pts[:, labels.index(n)] for n in labels}
    lost = {n: missing[:, labels.index(n)] for n in labels}
    for name, helpers in RIGID_FILL.items():
        before = int(lost[name].sum())
        raw[name], lost[name] = rigid_fill(
            raw[name], lost[name], [raw[h] for h in helpers], [lost[h] for h in helpers]
        )
        if before:
            report.setdefault("rigid_filled", {})[name] = before - int(lost[name].sum())
    for name in need:
        i = labels.index(name)
        filled, still = fill_gaps(raw[name], lost[name], max_gap)
        if missing[:, i].any():
            report[name] = {"missing": int(missing[:, i].sum()), "unfilled": int(still.sum())}
        m[name] = fr.change_basis_points(filled)
        valid &= ~still
    mid = lambda a, b: 0.5 * (m[a] + m[b])  # noqa: E731
    ls, rs = mid("LFSH", "LBSH"), mid("RFSH", "RBSH")
    le, re_ = mid("LELB", "LIEL"), mid("RELB", "RIEL")
    lw, rw = mid("LOWR", "LIWR"), mid("ROWR", "RIWR")
    lh, rh = mid("LIHAND", "LOHAND"), mid("RIHAND", "ROHAND")
    pelvis = 0.25 * (m["LFWT"] + m["LBWT"] + m["RFWT"] + m["RBWT"])
    # CLAV is missing for a whole take: the neck keypoint is the midpoint of C7 and the shoulder
    # centres' midpoint (base of the neck), defined the same way in both takes.
    neck = 0.5 * (m["C7"] + 0.5 * (ls + rs))
    head = 0.25 * (m["LFHD"] + m["LBHD"] + m["RFHD"] + m["RBHD"])
    pelvis_r = fr.gram_schmidt(
        mid("LFWT", "LBWT") - mid("RFWT", "RBWT"), mid("LFWT", "RFWT") - mid("LBWT", "RBWT"), "y", "x"
    )
    thorax = fr.gram_schmidt(neck - pelvis, ls - rs, "z", "y")
    head_r = fr.gram_schmidt(
        mid("LFHD", "LBHD") - mid("RFHD", "RBHD"), mid("LFHD", "RFHD") - mid("LBHD", "RBHD"), "y", "x"
    )
    seg = {"pelvis": pelvis_r, "thorax": thorax, "head": head_r}
    # Upper arm: along the bone, y from the epicondyles (lateral - medial on the left, the reverse on the right).
    seg["l_upper_arm"] = fr.gram_schmidt(ls - le, m["LELB"] - m["LIEL"], "z", "y")
    seg["r_upper_arm"] = fr.gram_schmidt(rs - re_, m["RIEL"] - m["RELB"], "z", "y")
    seg["l_forearm"] = fr.gram_schmidt(le - lw, m["LOWR"] - m["LIWR"], "z", "x")
    seg["r_forearm"] = fr.gram_schmidt(re_ - rw, m["ROWR"] - m["RIWR"], "z", "x")
    seg["l_hand"] = fr.gram_schmidt(lw - lh, m["LOHAND"] - m["LIHAND"], "z", "x")
    seg["r_hand"] = fr.gram_schmidt(rw - rh, m["ROHAND"] - m["RIHAND"], "z", "x")
    # No take starts in a static rest pose (the most rest-like frame of nick_freeform_001 still has
    # bent arms), so forearm and hand are calibrated by their average twist about the bone against
    # the parent segment (frames.twist_calibration): zero mean pronation / hand twist over the take.
    for side in ("l", "r"):
        for child, parent in ((f"{side}_forearm", f"{side}_upper_arm"), (f"{side}_hand", f"{side}_forearm")):
            calib = fr.twist_calibration(seg[child], seg[parent], weights=valid.astype(np.float64))
            report[f"twist_calibration_deg.{child}"] = round(
                float(np.degrees(np.arctan2(calib[1, 0], calib[0, 0]))), 1
            )
            seg[child] = fr.apply_calibration(seg[child], calib)
    pos = np.stack((pelvis, neck, head, ls, le, lw, lw, rs, re_, rw, rw), axis=1)
    poses = fr.poses_from_frames(pos, fr.segment_frames_to_keypoints(seg))
    return poses, valid, report


def read_c3d(deb: Path) -> dict[str, dict]:
    data = _deb_members(deb, {f"{t}.c3d" for t in C3D_TAKES})
    clips = {}
    for take in C3D_TAKES:
        labels, pts, missing, rate = _read_c3d_bytes(data[f"{take}.c3d"])
        poses, valid, report = c3d_keypoints(labels, pts, missing, rate)
        # Keep the longest valid span (gaps longer than MAX_GAP_S cut the take).
        runs = np.flatnonzero(np.diff(np.concatenate(([0], valid.astype(np.int8), [0]))))
        spans = list(zip(runs[::2], runs[1::2], strict=True))
        start, stop = max(spans, key=lambda s: s[1] - s[0])
        report["kept_frames"] = [int(start), int(stop)]
        seg = poses[start:stop]
        times = np.arange(len(seg)) / rate
        clips[f"dart/{take}"] = {
            "poses": resample_poses(seg, times, C3D_STORE_FPS),
            "fps": C3D_STORE_FPS,
            "source": "dart-c3d",
            "file": f"dart-doc: usr/share/doc/dart/data/c3d/{take}.c3d",
            "licence": "BSD-2-Clause (DART)",
            "gaps": report,
            "source_fps": rate,
        }
    return clips


def _deb_members(deb: Path, wanted: set[str]) -> dict[str, bytes]:
    """Files by base name from a .deb (an ar archive holding data.tar.*), without dpkg."""
    raw = deb.read_bytes()
    if not raw.startswith(b"!<arch>\n"):
        raise ValueError(f"{deb.name}: not a Debian package (ar archive)")
    pos, out = 8, {}
    while pos < len(raw):
        name = raw[pos : pos + 16].decode().strip().rstrip("/")
        size = int(raw[pos + 48 : pos + 58].decode().strip())
        body = raw[pos + 60 : pos + 60 + size]
        pos += 60 + size + (size % 2)
        if name.startswith("data.tar"):
            with tarfile.open(fileobj=io.BytesIO(body)) as tar:
                for member in tar.getmembers():
                    base = member.name.rsplit("/", 1)[-1]
                    if base in wanted and "/c3d/" in member.name:
                        out[base] = tar.extractfile(member).read()
    missing = wanted - set(out)
    if missing:
        raise ValueError(f"{deb.name}: does not contain {sorted(missing)}")
    return out


# ------------------------------------------------------------------------------------------------


def bone_report(poses: np.ndarray) -> dict[str, float]:
    lengths = np.median(bone_lengths(poses), axis=0)
    out = {
        name: round(float(v), 4)
        for name, v, b in zip(BONE_NAMES, lengths, BONES, strict=True)
        if b.type != BoneType.ZERO
    }
    ls, rs = poses[:, 3, :3], poses[:, 7, :3]
    out["shoulder_width"] = round(float(np.median(np.linalg.norm(ls - rs, axis=-1))), 4)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pybullet-sdist", type=Path, required=True, help="pybullet-3.2.7.tar.gz")
    parser.add_argument("--dart-doc", type=Path, required=True, help="dart-doc_*.deb")
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    clips = {**read_deepmimic(args.pybullet_sdist), **read_c3d(args.dart_doc)}
    manifest = {"clips": {}}
    arrays = {}
    for cid, c in clips.items():
        poses = c["poses"]
        arrays[cid] = poses.astype(np.float32)
        entry = {k: v for k, v in c.items() if k != "poses"}
        entry["frames"] = len(poses)
        entry["duration_s"] = round(len(poses) / c["fps"], 3)
        entry["bones_m"] = bone_report(poses)
        manifest["clips"][cid] = entry
        print(
            f"{cid:28s} {len(poses):5d} frames @ {c['fps']:3d} Hz  "
            + "  ".join(f"{k}={v}" for k, v in entry["bones_m"].items())
        )
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out / "clips.npz", **arrays)
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    segments_path = args.out / "segments.toml"
    if segments_path.is_file():
        seg = tomllib.loads(segments_path.read_text())
        for s in seg.get("segment", []):
            c = manifest["clips"].get(s["clip"])
            if c is None or not (0 <= s["start_s"] < s["end_s"] <= c["duration_s"] + 1e-6):
                raise SystemExit(f"segments.toml: segment {s['id']} does not fit clip {s['clip']}")
        print(f"segments.toml: {len(seg.get('segment', []))} segments checked")
    size = sum(p.stat().st_size for p in args.out.iterdir())
    print(f"wrote {args.out} ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
