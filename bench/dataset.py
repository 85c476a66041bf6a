#!/usr/bin/env python
"""HPose dataset benchmark: bone scaling throughput, LeRobot export cost, full HPose-mini build.

Figures (one process, one core for the numpy parts):

* bone scaling: the vectorised :func:`scale_bones` on ``--frames`` frames vs the same algorithm as a
  plain per-frame Python loop (:func:`scale_bones_loop`), timed in interleaved rounds in the same
  run -> frames/s, ratio (three ways of calling the kernel, see :func:`bench_scaling`);
* export: ``LeRobotDataset.save_episode`` time for episodes of two lengths, fitted as
  ``t = a + b * frames`` (a = per-episode cost, b = per-frame cost);
* the full default build (``hube dataset build --recipe hpose-mini``) with 1 and 2 workers in the
  same run (shards written in parallel processes, merged by LeRobot's ``aggregate_datasets``):
  seconds, frames/s, parallel speed-up and efficiency, the merge's fixed and per-frame cost;
* the estimate for the paper's 62 M-frame HPose on a 16-core machine, computed from those measured
  figures (:func:`estimate_hpose62m` prints how);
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


def bench_scaling(n_frames: int, n_loop: int, call_frames: int, rounds: int = 5) -> dict:
    """Vectorised :func:`scale_bones` vs the per-frame Python loop, measured in interleaved rounds.

    The two are timed alternately (best of ``rounds`` each) so that load from other processes on a
    shared machine hits both alike. Three ways of calling the vectorised kernel on ``n_frames``:

    * ``out=``: one call writing into a reused output buffer -- the kernel's own throughput;
    * ``calls``: ``call_frames``-frame calls, each returning a new array -- how the export calls it
      (episode by episode; the allocator recycles the freed memory);
    * ``fresh``: one call returning a new ``n_frames`` array: also pays the OS's first-touch zeroing
      of ~0.6 GB of new pages (bounded by a plain copy into new memory, also printed). It is timed
      first in each round: right after the many small calls of ``calls``, the allocator's state made
      the next 0.6 GB allocation 3-4x slower here (0.5-0.7 vs 2.2 M frames/s), which is no property
      of the kernel.
    """
    clips = load_hpose_mini()
    base = np.concatenate([c.poses for c in clips])
    poses = np.resize(base, (n_frames, *base.shape[1:]))
    target = robot_body("g1").lengths
    ref = reference_lengths(poses)
    small = poses[:n_loop]
    np.testing.assert_allclose(
        scale_bones(small, target, ref), scale_bones_loop(small, target, ref), atol=1e-12
    )
    buf = np.empty_like(poses)

    def calls() -> None:
        for s in range(0, n_frames, call_frames):
            scale_bones(poses[s : s + call_frames], target, ref)

    kinds = {
        "fresh": lambda: scale_bones(poses, target, ref),
        "fresh_copy": lambda: poses.copy(),
        "out": lambda: scale_bones(poses, target, ref, out=buf),
        "calls": calls,
    }
    best = dict.fromkeys([*kinds, "loop"], float("inf"))
    for _ in range(rounds):
        for k, fn in kinds.items():
            best[k] = min(best[k], _best(fn, 1))
        best["loop"] = min(best["loop"], _best(lambda: scale_bones_loop(small, target, ref), 1))
    loop_fps = n_loop / best["loop"]
    res = {"scaling_frames": n_frames, "scaling_loop_frames": n_loop, "scaling_call_frames": call_frames}
    res["scaling_loop_fps"] = loop_fps
    for k, name in (("out", "vectorised"), ("calls", "vectorised_calls"), ("fresh", "vectorised_fresh")):
        res[f"scaling_{name}_fps"] = n_frames / best[k]
        res[f"scaling_{name}_speedup"] = n_frames / best[k] / loop_fps
    res["scaling_speedup"] = res["scaling_vectorised_speedup"]
    res["new_memory_copy_fps"] = n_frames / best["fresh_copy"]
    return res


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
    res = {f"{tag}_s_per_episode": t1 - per_frame * n1, f"{tag}_s_per_frame": per_frame}
    if fast:
        res.update(bench_merge(tmp, lengths, episodes))
    return res


def bench_merge(tmp: Path, lengths: tuple[int, int], episodes: int) -> dict:
    """LeRobot's ``aggregate_datasets`` on two copies of a shard: ``t = m0 + a_m * E + b_m * F``.

    Three merges (E episodes, F frames in all): the two export datasets (short and long episodes)
    and one more with 8x the short episodes; the 3x3 linear solve separates the fixed cost m0 (a
    merge's metadata and stats), the per-episode a_m and the per-frame b_m.
    """
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hube.datasets_cfg.export import _no_image_embedding

    n1, n2 = lengths
    many = tmp / f"export-{n1}-many"
    poses = np.resize(np.concatenate([c.poses for c in load_hpose_mini()]), (n1 + 1, 11, 7))
    ds = LeRobotDataset.create("local/bench", fps=30, root=many, features=features(), use_videos=False)
    arrays = episode_arrays(poses)
    with _no_image_embedding():
        for e in range(8 * episodes):
            _save(ds, arrays, n1, e)
    ds.finalize()
    rows, times = [], []
    for src, e, n in ((tmp / f"export-{n1}-True", episodes, n1), (many, 8 * episodes, n1),
                      (tmp / f"export-{n2}-True", episodes, n2)):  # fmt: skip
        t0 = time.perf_counter()
        aggregate_datasets(
            ["local/bench"] * 2, "local/bench", roots=[src, src], aggr_root=tmp / f"merged-{len(rows)}"
        )
        times.append(time.perf_counter() - t0)
        rows.append((1.0, 2 * e, 2 * e * n))
    m0, a_m, b_m = np.linalg.solve(np.array(rows), np.array(times))
    return {"merge_s_fixed_fit": float(m0), "merge_s_per_episode": max(float(a_m), 0.0),
            "merge_s_per_frame_fit": max(float(b_m), 0.0)}  # fmt: skip


def bench_builds(tmp: Path) -> dict:
    """The full HPose-mini build with 1 and 2 workers (same run), and a small 2-worker build.

    The small build (bodies human,g1) gives a second point for the merge: ``merge = m0 + m1 * frames``
    (m0: per-build fixed cost of ``aggregate_datasets``, m1: per-frame copy cost).
    """
    res: dict = {}
    for workers in (1, 2):
        r = build_dataset("hpose-mini", root=tmp / f"hpose-mini-w{workers}", progress=False, workers=workers)
        size = sum(p.stat().st_size for p in r.root.rglob("*") if p.is_file())
        tag = f"build_w{workers}"
        res.update({f"{tag}_s": r.seconds, f"{tag}_write_s": r.write_seconds, f"{tag}_merge_s": r.merge_seconds,
                    f"{tag}_fps": r.frames / r.seconds, f"{tag}_write_fps": r.frames / r.write_seconds})  # fmt: skip
        res.update({"build_episodes": r.episodes, "build_frames": r.frames, "build_bodies": len(r.bodies),
                    "build_tasks": r.tasks, "build_size_mb": size / 1e6})  # fmt: skip
        print(f"hpose-mini build, {workers} worker(s): {r.seconds:.1f} s ({r.write_seconds:.1f} s writing, "
              f"{r.merge_seconds:.1f} s merging), {r.episodes} episodes, {r.frames} frames, {len(r.bodies)} bodies, "
              f"{r.tasks} tasks, {size / 1e6:.1f} MB -> {r.frames / r.write_seconds:.0f} frames/s written")  # fmt: skip
        shutil.rmtree(r.root, ignore_errors=True)
    # keys kept from the one-worker figures
    res["build_s"], res["build_fps"] = res["build_w1_s"], res["build_w1_fps"]
    res["export_parallel_speedup_2_workers"] = res["build_w1_write_s"] / res["build_w2_write_s"]
    res["export_parallel_efficiency_2_workers"] = res["export_parallel_speedup_2_workers"] / 2
    small = build_dataset("hpose-mini", root=tmp / "small", bodies="human,g1", progress=False, workers=2)
    m1 = (res["build_w2_merge_s"] - small.merge_seconds) / max(res["build_frames"] - small.frames, 1)
    res["merge_s_per_frame"] = max(m1, 0.0)
    res["merge_s_fixed"] = max(small.merge_seconds - res["merge_s_per_frame"] * small.frames, 0.0)
    print(f"export with 2 workers: {res['export_parallel_speedup_2_workers']:.2f}x the 1-worker write "
          f"(parallel efficiency {res['export_parallel_efficiency_2_workers']:.2f}, {os.cpu_count()} cpus, shared); "
          f"merge = {res['merge_s_fixed']:.2f} s + {res['merge_s_per_frame'] * 1e6:.1f} us/frame "
          f"(from a {small.frames}-frame and a {res['build_frames']}-frame build)")  # fmt: skip
    return res


def estimate_hpose62m(res: dict, frames: float = 62e6, ep_len: int = 300, workers: int = 16) -> dict:
    """The paper's HPose (62 M frames, ~300-frame episodes) on ``workers`` cores, from this run's figures.

    per-frame write cost at 300-frame episodes:
        c = c_build - a / L_mini + a / 300
    with c_build the measured one-worker write seconds per frame of the HPose-mini build (scaling,
    state/goal/action arrays, LeRobot's save_episode, finalize), L_mini its mean episode length and a
    the per-episode save_episode cost (fitted above). The write parallelises over shards:
        T = frames * c / (workers * E) + merge(frames)
    with E the measured 2-worker parallel efficiency (assumed to hold at 16 workers: the shards share
    nothing but the disk) and merge(frames) = frames * (a_m / 300 + b_m), serial: LeRobot's
    aggregate_datasets copies every frame through pandas once, at a_m per episode and b_m per frame
    (:func:`bench_merge`).
    """
    if "build_w1_write_s" not in res:
        # no builds measured (--skip-build): save_episode fit + scaling, perfect scaling assumed
        c = (
            res["export_s_per_episode"] / ep_len
            + res["export_s_per_frame"]
            + 1 / res["scaling_vectorised_fps"]
        )
        total = frames * c / workers
        merge = frames * (res["merge_s_per_episode"] / ep_len + res["merge_s_per_frame_fit"])
        total += merge
        how = (f"--skip-build: c = a/{ep_len} + b + 1/scaling_fps = {c * 1e6:.1f} us/frame, efficiency 1 assumed, "
               f"+ serial merge {merge / 3600:.2f} h")  # fmt: skip
        print(f"estimate for {frames / 1e6:.0f} M frames on {workers} workers: {total / 3600:.2f} h ({how})")
        return {"hpose62m_estimate_h_16_workers": total / 3600, "hpose62m_estimate_how": how}
    l_mini = res["build_frames"] / res["build_episodes"]
    c_build = res["build_w1_write_s"] / res["build_frames"]
    a = res["export_s_per_episode"]
    c = max(c_build - a / l_mini + a / ep_len, res["export_s_per_frame"])
    eff = min(res["export_parallel_efficiency_2_workers"], 1.0)
    write_h = frames * c / (workers * eff) / 3600
    # Two measurements of the merge's per-frame cost: the three-merge fit and the two real builds.
    # On a shared machine they can disagree several-fold; the estimate takes the larger one.
    merge_fit = res["merge_s_per_episode"] / ep_len + res["merge_s_per_frame_fit"]
    merge_frame = max(merge_fit, res.get("merge_s_per_frame", 0.0))
    merge_h = frames * merge_frame / 3600
    how = (f"c = c_build {c_build * 1e6:.1f} us - a {a * 1e3:.1f} ms / L_mini {l_mini:.0f} + a / {ep_len} = "
           f"{c * 1e6:.1f} us/frame; write {frames / 1e6:.0f} M * c / ({workers} * E {eff:.2f}) = {write_h:.2f} h; "
           f"merge (serial, one aggregate_datasets over the shards) {frames / 1e6:.0f} M * max(a_m / {ep_len} + b_m "
           f"= {merge_fit * 1e6:.1f} us, builds {res.get('merge_s_per_frame', 0.0) * 1e6:.1f} us) = {merge_h:.2f} h")  # fmt: skip
    ideal_h = frames * c / workers / 3600 + merge_h
    print(f"estimate for {frames / 1e6:.0f} M frames ({ep_len}-frame episodes) on {workers} workers: "
          f"{write_h + merge_h:.2f} h (with efficiency 1: {ideal_h:.2f} h)\n  {how}")  # fmt: skip
    return {"hpose62m_estimate_h_16_workers": write_h + merge_h, "hpose62m_write_h": write_h,
            "hpose62m_merge_h": merge_h, "hpose62m_s_per_frame_300": c, "hpose62m_estimate_h_ideal_efficiency": ideal_h,
            "hpose62m_estimate_how": how}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--frames", type=int, default=1_000_000, help="frames for the vectorised bone scaling"
    )
    parser.add_argument(
        "--loop-frames", type=int, default=20_000, help="frames for the per-frame Python loop"
    )
    parser.add_argument(
        "--call-frames", type=int, default=2000, help="frames per call for the episode-by-episode figure"
    )
    parser.add_argument("--skip-build", action="store_true", help="skip the HPose-mini builds")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    res: dict = {
        "machine": f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cpus, python {platform.python_version()}".strip()
    }
    res.update(bench_scaling(args.frames, args.loop_frames, args.call_frames))
    loop = res["scaling_loop_fps"]
    print(f"bone scaling, per-frame Python loop: {loop / 1e3:.1f} k frames/s ({args.loop_frames} frames)")
    for name, what in (("vectorised", f"{args.frames} frames, one call, out= buffer"),
                       ("vectorised_calls", f"{args.frames} frames in {args.call_frames}-frame calls"),
                       ("vectorised_fresh", f"{args.frames} frames, one call, new output")):  # fmt: skip
        print(f"  vectorised ({what}): {res[f'scaling_{name}_fps'] / 1e6:.2f} M frames/s "
              f"-> {res[f'scaling_{name}_speedup']:.0f}x the loop")  # fmt: skip
    print(f"  (a plain copy into new memory runs at {res['new_memory_copy_fps'] / 1e6:.1f} M frames/s here: "
          "the OS zeroing fresh pages bounds the 'new output' figure)")  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="hpose-bench-"))
    try:
        res.update(bench_export(tmp, fast=False))
        res.update(bench_export(tmp, fast=True))
        res["export_fps_long_episodes"] = 1.0 / res["export_s_per_frame"]
        print(f"export (LeRobot save_episode, stock): {res['export_stock_lerobot_s_per_episode'] * 1e3:.0f} ms per episode + "
              f"{res['export_stock_lerobot_s_per_frame'] * 1e6:.0f} us per frame")  # fmt: skip
        print(f"export (as build_dataset writes):    {res['export_s_per_episode'] * 1e3:.0f} ms per episode + "
              f"{res['export_s_per_frame'] * 1e6:.1f} us per frame")  # fmt: skip
        print(f"merge (LeRobot aggregate_datasets):  {res['merge_s_fixed_fit']:.2f} s per merge + "
              f"{res['merge_s_per_episode'] * 1e3:.1f} ms per episode + "
              f"{res['merge_s_per_frame_fit'] * 1e6:.1f} us per frame")  # fmt: skip
        if not args.skip_build:
            res.update(bench_builds(tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    res.update(estimate_hpose62m(res))
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {res['peak_rss_mb']:.0f} MB  ({res['machine']})")
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
