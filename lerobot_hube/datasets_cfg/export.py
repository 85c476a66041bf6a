"""Recipes -> clips -> bone-scaled episodes -> LeRobotDataset v3 (DESIGN.md, "HPose as a LeRobotDataset").

Per frame ``t`` of an episode (the clip's last frame has no successor and is dropped):

* ``observation.state`` (77,) float32 = s_t, the 11 poses ``<kp>.<x|y|z|qx|qy|qz|qw>``;
* ``observation.goal``  (21,) float32 = head, l_hand, r_hand poses of s_{t+1};
* ``action``            (77,) float32 = s_{t+1};
* ``task`` = the situation sentence.

An episode is one clip on one body (the human original or the clip bone-scaled to a robot), in
the episode frame (origin and heading of the first frame's pelvis), at the recipe's integer fps.
Per-episode provenance (source, clip id, base label, body, licence, split, sentence) is written to
``meta/hpose_episodes.jsonl`` beside LeRobot's own metadata and read back by :func:`read_provenance`.

Safety: the dataset is written to a temporary sibling folder and moved onto the target only when
complete; the previous dataset (if any) is removed only after the new one is in place.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
import tomllib
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np

from lerobot_hube.datasets_cfg.annotate import annotate
from lerobot_hube.datasets_cfg.clips import Clip, DatasetError, resample_clip, to_episode_frame
from lerobot_hube.datasets_cfg.scaling import Body, apply_body, resolve_bodies
from lerobot_hube.skeleton import (
    END_EFFECTOR_INDICES,
    GOAL_DIM,
    STATE_DIM,
    canonicalize_poses,
    goal_feature_names,
    state_feature_names,
)

RECIPE_DIR = Path(str(files("lerobot_hube.datasets_cfg") / "recipes"))
PROVENANCE_FILE = "hpose_episodes.jsonl"
RECIPE_FILE = "hpose_recipe.json"


def features() -> dict:
    """The dataset's feature spec (DESIGN schema), as ``LeRobotDataset.create`` takes it."""
    names = state_feature_names()
    return {
        "observation.state": {"dtype": "float32", "shape": (STATE_DIM,), "names": names},
        "observation.goal": {"dtype": "float32", "shape": (GOAL_DIM,), "names": goal_feature_names()},
        "action": {"dtype": "float32", "shape": (STATE_DIM,), "names": names},
    }


@dataclass
class Recipe:
    name: str
    fps: int
    bodies: str | list[str]
    sources: list[dict]
    annotator: dict = field(default_factory=dict)
    repo_id: str = "local/hpose-mini"
    licence: str = "other"
    licence_note: str = ""
    description: str = ""
    path: Path | None = None


def recipe_names() -> list[str]:
    return sorted(p.stem for p in RECIPE_DIR.glob("*.toml"))


def load_recipe(name_or_path: str | Path) -> Recipe:
    """A recipe by name (``hpose-mini``) or TOML path; errors list the known names."""
    p = Path(name_or_path)
    path = p if p.suffix == ".toml" and p.is_file() else RECIPE_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise DatasetError(
            f"unknown recipe {str(name_or_path)!r}; known recipes: {', '.join(recipe_names())} (or a path to a .toml file)"
        )
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise DatasetError(f"recipe {path.name}: not valid TOML ({exc})") from exc
    try:
        fps = raw["fps"]
        if not isinstance(fps, int) or fps <= 0:
            raise DatasetError(
                f"recipe {path.name}: fps must be a positive integer (LeRobot requires it), got {fps!r}"
            )
        return Recipe(
            name=raw.get("name", path.stem),
            fps=fps,
            bodies=raw.get("bodies", "all"),
            sources=list(raw["source"]),
            annotator=dict(raw.get("annotator", {})),
            repo_id=raw.get("repo_id", f"local/{path.stem}"),
            licence=raw.get("licence", "other"),
            licence_note=raw.get("licence_note", ""),
            description=raw.get("description", ""),
            path=path,
        )
    except KeyError as exc:
        raise DatasetError(f"recipe {path.name}: missing required field {exc}") from exc


def load_source(src: dict, source_path: str | Path | None = None) -> list[Clip]:
    """Clips from one ``[[source]]`` entry of a recipe (``source_path`` overrides its ``path``)."""
    kind = src.get("type")
    if kind == "hpose-mini":
        from lerobot_hube.datasets_cfg.hpose_mini import SPLITS, load_hpose_mini

        return load_hpose_mini(splits=tuple(src.get("splits", SPLITS)))
    path = source_path or src.get("path")
    if not path:
        raise DatasetError(
            f"source type {kind!r} needs a folder: set `path` in the recipe's [[source]] or pass --source DIR"
        )
    from lerobot_hube.datasets_cfg import converters

    return converters.load(kind, Path(path), src)


def _default_root(repo_id: str) -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(HF_LEROBOT_HOME) / repo_id


def _progress(iterable, total: int, desc: str, enabled: bool):
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="ep")


def episode_arrays(poses: np.ndarray) -> dict[str, np.ndarray]:
    """``observation.state`` / ``observation.goal`` / ``action`` arrays (T-1, D) float32 from poses (T, 11, 7)."""
    flat = canonicalize_poses(poses)
    state = flat[:-1].reshape(len(flat) - 1, -1)
    nxt = flat[1:]
    return {
        "observation.state": state.astype(np.float32),
        "observation.goal": nxt[:, list(END_EFFECTOR_INDICES)].reshape(len(nxt), -1).astype(np.float32),
        "action": nxt.reshape(len(nxt), -1).astype(np.float32),
    }


@dataclass
class BuildReport:
    root: Path
    episodes: int
    frames: int
    tasks: int
    bodies: list[str]
    skipped_bodies: dict[str, str]
    dropped_clips: list[str]
    seconds: float

    def summary(self) -> str:
        lines = [
            f"wrote {self.root}",
            f"  {self.episodes} episodes, {self.frames} frames, {self.tasks} distinct tasks, {len(self.bodies)} bodies "
            f"({', '.join(self.bodies)}) in {self.seconds:.1f} s",
        ]
        for name, why in self.skipped_bodies.items():
            lines.append(f"  skipped body {name}: {why}")
        for c in self.dropped_clips:
            lines.append(f"  dropped clip {c}")
        return "\n".join(lines)


def build_dataset(
    recipe: str | Path | Recipe = "hpose-mini",
    repo_id: str | None = None,
    root: str | Path | None = None,
    fps: int | None = None,
    bodies: str | list[str] | None = None,
    source_path: str | Path | None = None,
    progress: bool = True,
) -> BuildReport:
    """Build the recipe's LeRobotDataset into ``root`` (default ``$HF_LEROBOT_HOME/<repo_id>``)."""
    t0 = time.perf_counter()
    rec = recipe if isinstance(recipe, Recipe) else load_recipe(recipe)
    repo_id = repo_id or rec.repo_id
    fps = int(fps or rec.fps)
    if fps <= 0:
        raise DatasetError(f"fps must be a positive integer, got {fps}")
    root = Path(root) if root is not None else _default_root(repo_id)
    clips: list[Clip] = []
    dropped: list[str] = []
    for src in rec.sources:
        clips.extend(load_source(src, source_path))
        if src.get("type") != "hpose-mini":
            from lerobot_hube.datasets_cfg.converters import LAST_REPORT

            dropped.extend(LAST_REPORT)
    clips = annotate(clips, rec.annotator)
    body_list, skipped = resolve_bodies(bodies if bodies is not None else rec.bodies)
    if not body_list:
        raise DatasetError(
            "no body to build for: every robot failed to load (see the skipped list) and 'human' was not asked for"
        )
    prepared = []
    for c in clips:
        r = resample_clip(c, fps)
        if r.num_frames < 2:
            dropped.append(f"{c.clip_id}: shorter than 2 frames at {fps} fps")
            continue
        prepared.append(r.with_poses(to_episode_frame(r.poses)))
    if not prepared:
        raise DatasetError("no clip left to export (all were dropped)")

    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.building-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        provenance = _write(tmp, repo_id, fps, prepared, body_list, progress)
        meta = tmp / "meta"
        with open(meta / PROVENANCE_FILE, "w") as f:
            for row in provenance:
                f.write(json.dumps(row) + "\n")
        (meta / RECIPE_FILE).write_text(
            json.dumps(
                {
                    "recipe": rec.name,
                    "fps": fps,
                    "bodies": [b.name for b in body_list],
                    "licence": rec.licence,
                    "licence_note": rec.licence_note,
                    "description": rec.description,
                    "skipped_bodies": skipped,
                    "dropped_clips": dropped,
                },
                indent=1,
            )
        )
        _replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    frames = sum(r["length"] for r in provenance)
    tasks = len({r["task"] for r in provenance})
    return BuildReport(
        root,
        len(provenance),
        frames,
        tasks,
        [b.name for b in body_list],
        skipped,
        dropped,
        time.perf_counter() - t0,
    )


def _write(
    tmp: Path, repo_id: str, fps: int, clips: list[Clip], bodies: list[Body], progress: bool
) -> list[dict]:
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    # LeRobot runs a `datasets` map per episode; its bars would bury ours (one bar over episodes).
    bars = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()
    try:
        with _no_image_embedding():
            return _write_episodes(LeRobotDataset, tmp, repo_id, fps, clips, bodies, progress)
    finally:
        if bars:
            datasets.enable_progress_bars()


@contextlib.contextmanager
def _no_image_embedding():
    """Skip LeRobot's per-row ``embed_images`` pass while writing HPose episodes.

    LeRobot 0.6.1 runs ``datasets.Dataset.map(embed_table_storage, batched=False)`` on every saved
    episode to inline image bytes; for a table without image/audio features that map returns each
    row unchanged but costs ~0.6 ms per frame, most of the export time. HPose features are numeric
    only (checked here), so the pass is replaced by the identity for the duration of the build.
    """
    import lerobot.datasets.dataset_writer as writer

    if not hasattr(writer, "embed_images") or any(
        f["dtype"] in ("image", "video") for f in features().values()
    ):
        yield
        return
    original = writer.embed_images
    writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        writer.embed_images = original


def _write_episodes(
    LeRobotDataset, tmp: Path, repo_id: str, fps: int, clips: list[Clip], bodies: list[Body], progress: bool
) -> list[dict]:
    ds = LeRobotDataset.create(
        repo_id, fps=fps, root=tmp, features=features(), use_videos=False, robot_type="hpose"
    )
    provenance = []
    jobs = [(ci, bi) for ci in range(len(clips)) for bi in range(len(bodies))]
    for ci, bi in _progress(jobs, len(jobs), "episodes", progress):
        clip, body = clips[ci], bodies[bi]
        arrays = episode_arrays(apply_body(clip.poses, body))
        n = len(arrays["action"])
        # Paraphrases rotate over bodies so that every sentence of a segment is used.
        task = clip.sentences[(ci + bi) % len(clip.sentences)]
        ep_index = len(provenance)
        buffer = {
            "size": n,
            "task": [task] * n,
            **arrays,
            "timestamp": (np.arange(n) / fps).astype(np.float32),
            "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": ep_index,
            "index": np.zeros(n, dtype=np.int64),  # set by LeRobot
            "task_index": np.zeros(n, dtype=np.int64),  # set by LeRobot
        }
        ds.save_episode(episode_data=buffer)
        provenance.append(
            {
                "episode_index": ep_index, "clip_id": clip.clip_id, "source": clip.source, "source_clip": clip.source_clip,
                "base_label": clip.base_label, "body": body.name, "licence": clip.licence,
                "body_licence": body.licence, "split": clip.split, "task": task, "length": n, "fps": fps,
            }
        )  # fmt: skip
    ds.finalize()
    return provenance


def _replace(new: Path, target: Path) -> None:
    """Move ``new`` onto ``target``; the old target is kept until the new one is in place."""
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.old-{os.getpid()}"
        if old.exists():
            shutil.rmtree(old)
        target.rename(old)
    try:
        new.rename(target)
    except BaseException:
        if old is not None:
            old.rename(target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def read_provenance(root: str | Path) -> list[dict]:
    """Per-episode provenance of a built HPose dataset (episode order), from ``meta/hpose_episodes.jsonl``."""
    path = Path(root) / "meta" / PROVENANCE_FILE
    if not path.is_file():
        raise DatasetError(
            f"{path}: no HPose provenance here; is {root} a dataset built by `hube dataset build`?"
        )
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def read_build_info(root: str | Path) -> dict:
    return json.loads((Path(root) / "meta" / RECIPE_FILE).read_text())


def push_dataset(root: str | Path, repo_id: str, private: bool = False) -> None:
    """Upload a built dataset with LeRobot's own ``push_to_hub`` and the recipe's real licence."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = read_build_info(root)
    provenance = read_provenance(root)
    licences = sorted({r["licence"] for r in provenance})
    ds = LeRobotDataset(repo_id, root=root)
    tags = ["hpose", "hube", "humanoid", "motion-capture"]
    bodies = sorted({r["body"] for r in provenance})
    description = (
        f"{info.get('description', '')}\n\nHPose dataset built by lerobot-hube (`hube dataset build --recipe "
        f"{info.get('recipe')}`): {len(provenance)} episodes (one per clip and body), bodies: {', '.join(bodies)}. "
        f"Per-episode provenance (source, clip, base label, body, licence, split) in meta/{PROVENANCE_FILE}.\n\n"
        f"Licences: {info.get('licence_note') or '; '.join(licences)}."
    )
    ds.push_to_hub(
        tags=tags,
        license=info.get("licence", "other"),
        private=private,
        push_videos=False,
        dataset_description=description,
    )
