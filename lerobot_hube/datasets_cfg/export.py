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

Parallel builds (``workers=N``): the (clip, body) episode list, in its fixed order, is cut into N
contiguous shards of about equal frame counts; each shard is written by its own process as a
complete LeRobotDataset in a temporary folder, and the shards are merged in order by LeRobot's own
``lerobot.datasets.aggregate.aggregate_datasets`` (episode, frame and task indices renumbered, stats
aggregated). Because the shards are contiguous and in order, the merged dataset has the same
episodes in the same order, and the same task indices (first appearance), as a one-process build.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import shutil
import time
import tomllib
import warnings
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
    workers: int = 1
    write_seconds: float = 0.0  # writing the episodes (all shards, wall clock)
    merge_seconds: float = 0.0  # aggregating the shards (0 for a one-process build)

    def summary(self) -> str:
        lines = [
            f"wrote {self.root}",
            f"  {self.episodes} episodes, {self.frames} frames, {self.tasks} distinct tasks, {len(self.bodies)} bodies "
            f"({', '.join(self.bodies)}) in {self.seconds:.1f} s",
        ]
        if self.workers > 1:
            lines.append(
                f"  {self.workers} workers: {self.write_seconds:.1f} s writing shards, "
                f"{self.merge_seconds:.1f} s merging (LeRobot aggregate_datasets)"
            )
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
    workers: int = 1,
) -> BuildReport:
    """Build the recipe's LeRobotDataset into ``root`` (default ``$HF_LEROBOT_HOME/<repo_id>``).

    ``workers`` > 1 writes contiguous shards of the episode list in that many processes and merges
    them with LeRobot's ``aggregate_datasets`` (module docstring); the result equals a one-process
    build's episodes, frames, tasks and provenance.
    """
    t0 = time.perf_counter()
    if not isinstance(workers, int) or workers < 1:
        raise DatasetError(f"workers must be a positive integer (processes writing shards), got {workers!r}")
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
    shards = root.parent / f".{root.name}.shards-{os.getpid()}"
    for stale in (tmp, shards):
        if stale.exists():
            shutil.rmtree(stale)
    jobs = [(ci, bi) for ci in range(len(prepared)) for bi in range(len(body_list))]
    workers = min(workers, len(jobs))
    merge_s = 0.0
    try:
        t_write = time.perf_counter()
        if workers == 1:
            provenance = _write(tmp, repo_id, fps, prepared, body_list, progress)
            write_s = time.perf_counter() - t_write
        else:
            provenance, write_s, merge_s = _write_parallel(
                tmp, shards, repo_id, fps, prepared, body_list, jobs, workers, progress
            )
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
    finally:
        shutil.rmtree(shards, ignore_errors=True)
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
        workers=workers,
        write_seconds=write_s,
        merge_seconds=merge_s,
    )


def _write(
    tmp: Path,
    repo_id: str,
    fps: int,
    clips: dict[int, Clip] | list[Clip],
    bodies: list[Body],
    progress: bool,
    jobs: list[tuple[int, int]] | None = None,
    first_index: int = 0,
) -> list[dict]:
    """Write the episodes ``jobs`` ((clip, body) indices, default all) as one LeRobotDataset at ``tmp``.

    Provenance rows are numbered from ``first_index`` (the episode's index in the whole build).
    """
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if jobs is None:
        jobs = [(ci, bi) for ci in range(len(clips)) for bi in range(len(bodies))]
    # LeRobot runs a `datasets` map per episode; its bars would bury ours (one bar over episodes).
    bars = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()
    try:
        with _no_image_embedding():
            return _write_episodes(
                LeRobotDataset, tmp, repo_id, fps, clips, bodies, jobs, first_index, progress
            )
    finally:
        if bars:
            datasets.enable_progress_bars()


def _write_shard(task: tuple) -> list[dict]:
    """One worker process: a shard (contiguous run of episodes) as its own LeRobotDataset."""
    root, repo_id, fps, clips, bodies, jobs, first_index = task
    return _write(root, repo_id, fps, clips, bodies, False, jobs, first_index)


def split_shards(lengths: list[int], workers: int) -> list[tuple[int, int]]:
    """Cut episodes (frame counts, in order) into <= ``workers`` contiguous [start, stop) runs of ~equal frames.

    Shard ``k`` ends at the first episode whose cumulative frame count reaches ``k/N`` of the total,
    so every shard is non-empty and the concatenation of the shards is the original order.
    """
    n = len(lengths)
    workers = max(1, min(workers, n))
    cum = np.cumsum(lengths)
    cuts = [0]
    for k in range(1, workers):
        cut = int(np.searchsorted(cum, cum[-1] * k / workers, side="left")) + 1
        cut = min(max(cut, cuts[-1] + 1), n - (workers - k))  # non-empty on both sides
        cuts.append(cut)
    cuts.append(n)
    return list(itertools.pairwise(cuts))


def _pool_context():
    """``fork`` where the OS has it (the workers inherit the imported LeRobot: no 5-20 s re-import each);
    ``spawn`` elsewhere."""
    import multiprocessing as mp

    return mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")


def _write_parallel(
    tmp: Path,
    shards: Path,
    repo_id: str,
    fps: int,
    clips: list[Clip],
    bodies: list[Body],
    jobs: list[tuple[int, int]],
    workers: int,
    progress: bool,
) -> tuple[list[dict], float, float]:
    """Shards in ``workers`` processes under ``shards/``, merged in order into ``tmp``.

    Returns the provenance (whole-build episode order), the wall-clock write and merge seconds.
    """
    from concurrent.futures import ProcessPoolExecutor

    from lerobot.datasets.aggregate import aggregate_datasets

    t0 = time.perf_counter()
    # frames per episode = clip frames - 1 (the last frame has no successor), the same for every body
    runs = split_shards([clips[ci].num_frames - 1 for ci, _ in jobs], workers)
    shards.mkdir(parents=True)
    tasks = []
    for k, (a, b) in enumerate(runs):
        part = jobs[a:b]
        used = {ci: clips[ci] for ci in sorted({ci for ci, _ in part})}  # only what this shard needs
        tasks.append((shards / f"shard-{k:03d}", repo_id, fps, used, bodies, part, a))
    with (
        ProcessPoolExecutor(max_workers=len(tasks), mp_context=_pool_context()) as pool,
        warnings.catch_warnings(),
    ):
        # Python 3.12 warns on fork() from a process with several OS threads. Ours are native pools
        # only (OpenBLAS workers, pyarrow's jemalloc background thread), which re-initialise through
        # their pthread_atfork handlers; no Python thread holds a lock, so the children are safe.
        warnings.filterwarnings(
            "ignore", message=r".*use of fork\(\) may lead to deadlocks", category=DeprecationWarning
        )
        futures = [pool.submit(_write_shard, t) for t in tasks]
        try:
            results = [f.result() for f in _progress(futures, len(futures), "shards", progress)]
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    t1 = time.perf_counter()
    provenance = [row for rows in results for row in rows]
    aggregate_datasets(
        repo_ids=[repo_id] * len(tasks),
        aggr_repo_id=repo_id,
        roots=[t[0] for t in tasks],
        aggr_root=tmp,
    )
    return provenance, t1 - t0, time.perf_counter() - t1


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
    LeRobotDataset,
    tmp: Path,
    repo_id: str,
    fps: int,
    clips: dict[int, Clip] | list[Clip],
    bodies: list[Body],
    jobs: list[tuple[int, int]],
    first_index: int,
    progress: bool,
) -> list[dict]:
    ds = LeRobotDataset.create(
        repo_id, fps=fps, root=tmp, features=features(), use_videos=False, robot_type="hpose"
    )
    provenance = []
    for ci, bi in _progress(jobs, len(jobs), "episodes", progress):
        clip, body = clips[ci], bodies[bi]
        arrays = episode_arrays(apply_body(clip.poses, body))
        n = len(arrays["action"])
        # Paraphrases rotate over bodies so that every sentence of a segment is used.
        task = clip.sentences[(ci + bi) % len(clip.sentences)]
        ep_index = len(provenance)  # in this dataset (a shard's own numbering in a parallel build)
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
                "episode_index": first_index + ep_index, "clip_id": clip.clip_id, "source": clip.source, "source_clip": clip.source_clip,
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
