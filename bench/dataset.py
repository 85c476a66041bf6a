#!/usr/bin/env python
"""HPose dataset benchmark: bone scaling throughput, LeRobot export cost, full HPose-mini build.

Figures (one process, one core for the numpy parts):

* bone scaling: the vectorised :func:`scale_bones` on ``--frames`` frames vs the same algorithm as a
  plain per-frame Python loop (:func:`scale_bones_loop`) measured in the same run -> frames/s, ratio;
* export: ``LeRobotDataset.save_episode`` time for episodes of two lengths, fitted as
  ``t = a + b * frames`` (a = per-episode cost, b = per-frame cost), and the resulting estimate for
  the paper's 62 M-frame HPose on a 16-core machine (shards built in parallel, one LeRobotDataset per
  worker, then merged with ``lerobot.datasets.aggregate.aggregate_datasets``);
* the full default build (``hube dataset build --recipe hpose-mini``): seconds, episodes, frames;
* peak resident memory of the process.

``--json`` prints one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lerobot_hube.datasets_cfg.export import build_dataset, episode_arrays, features
from lerobot_hube.datasets_cfg.hpose_mini import load_hpose_mini
from lerobot_hube.datasets_cfg.scaling import reference_lengths, robot_body, scale_bones, scale_bones_loop


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_scaling(n_frames: int, n_loop: int) -> dict:
    clips = load_hpose_mini()
    base = np.concatenate([c.poses for c in clips])
    poses = np.resize(base, (n_frames, *base.shape[1:]))
    target = robot_body("g1").lengths
    ref = reference_lengths(poses)
    t_vec = _best(lambda: scale_bones(poses, target, ref), 3)
    small = poses[:n_loop]
    t_loop = _best(lambda: scale_bones_loop(small, target, ref), 2)
    np.testing.assert_allclose(
        scale_bones(small, target, ref), scale_bones_loop(small, target, ref), atol=1e-12
    )
    vec_fps, loop_fps = n_frames / t_vec, n_loop / t_loop
    return {
        "scaling_frames": n_frames,
        "scaling_vectorised_fps": vec_fps,
        "scaling_loop_fps": loop_fps,
        "scaling_speedup": vec_fps / loop_fps,
    }


def _save(ds, arrays: dict, n: int, e: int) -> None:
    ds.save_episode(
        episode_data={
            "size": n,
            "task": ["You punch."] * n,
            **arrays,
            "timestamp": (np.arange(n) / 30).astype(np.float32),
            "frame_index": np.arange(n),
            "episode_index": e,
            "index": np.zeros(n, dtype=np.int64),
            "task_index": np.zeros(n, dtype=np.int64),
        }
    )


def bench_export(tmp: Path, fast: bool, lengths: tuple[int, int] = (30, 1500), episodes: int = 5) -> dict:
    """``save_episode`` cost ``a + b * frames``; ``fast`` = as build_dataset writes (no per-row image pass)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hube.datasets_cfg.export import _no_image_embedding

    poses = np.resize(np.concatenate([c.poses for c in load_hpose_mini()]), (max(lengths) + 1, 11, 7))
    out = {}
    for n in lengths:
        root = tmp / f"export-{n}-{fast}"
        ds = LeRobotDataset.create("local/bench", fps=30, root=root, features=features(), use_videos=False)
        arrays = episode_arrays(poses[: n + 1])
        ctx = _no_image_embedding() if fast else contextlib.nullcontext()
        t0 = time.perf_counter()
        with ctx:
            for e in range(episodes):
                _save(ds, arrays, n, e)
        ds.finalize()
        out[n] = (time.perf_counter() - t0) / episodes
    (n1, n2), (t1, t2) = lengths, (out[lengths[0]], out[lengths[1]])
    per_frame = (t2 - t1) / (n2 - n1)
    tag = "export" if fast else "export_stock_lerobot"
    return {f"{tag}_s_per_episode": t1 - per_frame * n1, f"{tag}_s_per_frame": per_frame}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--frames", type=int, default=1_000_000, help="frames for the vectorised bone scaling"
    )
    parser.add_argument(
        "--loop-frames", type=int, default=20_000, help="frames for the per-frame Python loop"
    )
    parser.add_argument("--skip-build", action="store_true", help="skip the full HPose-mini build")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    res: dict = {
        "machine": f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cpus, python {platform.python_version()}".strip()
    }
    res.update(bench_scaling(args.frames, args.loop_frames))
    print(f"bone scaling: vectorised {res['scaling_vectorised_fps'] / 1e6:.2f} M frames/s, per-frame loop "
          f"{res['scaling_loop_fps'] / 1e3:.1f} k frames/s -> {res['scaling_speedup']:.0f}x")  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="hpose-bench-"))
    try:
        res.update(bench_export(tmp, fast=False))
        res.update(bench_export(tmp, fast=True))
        res["export_fps_long_episodes"] = 1.0 / res["export_s_per_frame"]
        print(f"export (LeRobot save_episode, stock): {res['export_stock_lerobot_s_per_episode'] * 1e3:.0f} ms per episode + "
              f"{res['export_stock_lerobot_s_per_frame'] * 1e6:.0f} us per frame")  # fmt: skip
        print(f"export (as build_dataset writes):    {res['export_s_per_episode'] * 1e3:.0f} ms per episode + "
              f"{res['export_s_per_frame'] * 1e6:.1f} us per frame")  # fmt: skip
        if not args.skip_build:
            report = build_dataset("hpose-mini", root=tmp / "hpose-mini", progress=False)
            res.update({"build_s": report.seconds, "build_episodes": report.episodes, "build_frames": report.frames,
                        "build_bodies": len(report.bodies), "build_tasks": report.tasks,
                        "build_fps": report.frames / report.seconds})  # fmt: skip
            size = sum(p.stat().st_size for p in report.root.rglob("*") if p.is_file())
            res["build_size_mb"] = size / 1e6
            print(f"hpose-mini build: {report.seconds:.1f} s, {report.episodes} episodes, {report.frames} frames, "
                  f"{len(report.bodies)} bodies, {report.tasks} tasks, {size / 1e6:.1f} MB")  # fmt: skip
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    # The paper's HPose: 62 M frames. Episodes of ~300 frames (10 s at 30 fps) -> ~207 k episodes.
    frames, ep_len, workers = 62e6, 300, 16
    total = (
        frames / ep_len * res["export_s_per_episode"]
        + frames * res["export_s_per_frame"]
        + frames / res["scaling_vectorised_fps"]
    )
    res["hpose62m_estimate_h_16_workers"] = total / workers / 3600
    print(f"estimate for 62 M frames (300-frame episodes) on {workers} workers: {res['hpose62m_estimate_h_16_workers']:.2f} h "
          "(shards written in parallel, merged with lerobot.datasets.aggregate.aggregate_datasets)")  # fmt: skip
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {res['peak_rss_mb']:.0f} MB  ({res['machine']})")
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
