"""HPose-mini, the embedded default source: real DeepMimic and DART C3D clips cut into action segments.

The package ships ``data/hpose_mini/clips.npz`` (11 keypoint poses per frame per source clip),
``manifest.json`` (rates, licences, measured bone lengths) and ``segments.toml`` (hand-written
segments with 2-3 situation sentences each and a fixed train/val/test split). Rebuild the first two
from the public sources with ``scripts/build_hpose_mini.py``; loading needs neither source.
"""

from __future__ import annotations

import json
import tomllib
from importlib.resources import files
from pathlib import Path

import numpy as np

from lerobot_hube.datasets_cfg.clips import Clip, DatasetError
from lerobot_hube.skeleton import canonicalize_poses, validate_poses

DATA_DIR = Path(str(files("lerobot_hube.datasets_cfg") / "data" / "hpose_mini"))
SPLITS = ("train", "val", "test")


def load_segments(data_dir: Path = DATA_DIR) -> list[dict]:
    """The segment table of ``segments.toml`` (each: id, clip, start_s, end_s, base_label, split, sentences)."""
    path = data_dir / "segments.toml"
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(
            f"HPose-mini segment table not found at {path.name}; reinstall the package"
        ) from exc
    segs = raw.get("segment", [])
    for s in segs:
        if s.get("split") not in SPLITS:
            raise DatasetError(
                f"{path.name}: segment {s.get('id')} has split {s.get('split')!r}, expected one of {SPLITS}"
            )
    return segs


def load_hpose_mini(data_dir: Path = DATA_DIR, splits: tuple[str, ...] = SPLITS) -> list[Clip]:
    """HPose-mini's segments as clips at their source rate (poses in the source world frame)."""
    manifest = json.loads((data_dir / "manifest.json").read_text())["clips"]
    with np.load(data_dir / "clips.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    clips = []
    for s in load_segments(data_dir):
        if s["split"] not in splits:
            continue
        cid = s["clip"]
        if cid not in arrays:
            raise DatasetError(f"segments.toml: segment {s['id']} names clip {cid!r}, which clips.npz lacks")
        meta = manifest[cid]
        fps = float(meta["fps"])
        a = round(s["start_s"] * fps)
        b = min(round(s["end_s"] * fps) + 1, len(arrays[cid]))
        poses = canonicalize_poses(validate_poses(arrays[cid][a:b], what=f"HPose-mini {cid}", unit_tol=1e-5))
        clips.append(
            Clip(
                clip_id=f"hpose-mini/{s['id']}",
                poses=poses,
                fps=fps,
                source=meta["source"],
                base_label=s["base_label"],
                licence=meta["licence"],
                sentences=tuple(s["sentences"]),
                split=s["split"],
                source_clip=cid,
                extra={"start_s": s["start_s"], "end_s": s["end_s"], "file": meta["file"]},
            )
        )
    return clips
