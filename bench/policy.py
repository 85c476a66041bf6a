"""HuBE policy benchmark: forward latency and throughput, training speed, against the paper.

Not a test. Measured in one run on this machine:

* ``forward_b1_ms``      HubeNet forward at batch 1 (state, goal, cached text embedding -> 11 poses), no grad;
                         median over repeats. Also ``select_action_b1_ms`` (adds input checks) and
                         ``predict_poses_b1_ms`` (adds LeRobot's pre/post processors and the text-cache lookup).
* ``forward_b1024_per_s`` poses per second at batch 1024.
* ``train_step_per_s``   samples/s of forward + backward + AdamW at batch 256 in-process (no data loading).
* ``lerobot_train_mlp``  the real ``lerobot-train`` CLI on a synthetic HPose-schema dataset (4 x 300 frames):
                         samples/s and the share of each step spent loading data (LeRobot's own ``data_s``
                         and ``updt_s``; ``data_s`` includes the preprocessor, i.e. the cached text embedding).
* ``in_memory_train_mlp`` the same training through ``lerobot_hube.policies.hube.train_fast`` (whole dataset
                         as tensors, embeddings looked up by task index), as a ratio against lerobot-train.
* ratios against the paper's 0.0207 s per generated pose (HuBE, arXiv 2508.19002) measured on their
  machine: ``paper_ratio = 0.0207 s / ours`` (how many times faster than the paper's figure).
* ``closed_loop``        the whole closed-loop step on G1 (FK -> policy -> two-stage CLIK), as a ratio
                         against the CLIK-only step in the same run (:func:`closed_loop_step`).

    python bench/policy.py                  # both backbones + a lerobot-train run (about 2 min)
    python bench/policy.py --skip-train --json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

PAPER_S_PER_POSE = 0.0207  # HuBE paper: time per generated pose


def _timeit(fn, repeats: int, inner: int) -> float:
    """Median seconds per call over ``repeats`` blocks of ``inner`` calls."""
    for _ in range(max(3, inner)):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t) / inner)
    return statistics.median(times)


def _poses(rng: np.random.Generator, b: int, k: int) -> np.ndarray:
    from lerobot_hube import skeleton as sk

    pos = rng.normal(scale=0.3, size=(b, k, 3))
    q = sk.quat_canonical(sk.quat_normalize(rng.normal(size=(b, k, 4))))
    return np.concatenate((pos, q), -1).reshape(b, k * 7).astype(np.float32)


def bench_backbone(backbone: str, repeats: int) -> dict:
    from lerobot_hube.policies.hube import OBS_SITUATION_EMBEDDING, HubeConfig, HubePolicy

    rng = np.random.default_rng(0)
    policy = HubePolicy(HubeConfig(device="cpu", backbone=backbone)).eval()
    text = "A person waves goodbye to a friend with the right hand."
    out: dict = {"parameters": sum(p.numel() for p in policy.parameters())}

    def batch(b: int) -> dict:
        return {
            "observation.state": torch.tensor(_poses(rng, b, 11)),
            "observation.goal": torch.tensor(_poses(rng, b, 3)),
            OBS_SITUATION_EMBEDDING: torch.nn.functional.normalize(torch.randn(b, 384), dim=-1),
        }

    b1 = batch(1)
    # Inference latency as a deployed policy runs it (autograd fully off; training is timed apart).
    with torch.inference_mode():
        out["forward_b1_ms"] = 1e3 * _timeit(
            lambda: policy.model(
                b1["observation.state"], b1["observation.goal"], b1[OBS_SITUATION_EMBEDDING]
            ),
            repeats,
            200,
        )
        out["select_action_b1_ms"] = 1e3 * _timeit(lambda: policy.select_action(b1), repeats, 200)
        st, gl = b1["observation.state"].numpy(), b1["observation.goal"].numpy()
        policy.predict_poses(st, gl, text)  # loads the text encoder, caches the sentence
        out["predict_poses_b1_ms"] = 1e3 * _timeit(lambda: policy.predict_poses(st, gl, text), repeats, 50)
        big = batch(1024)
        s_big = _timeit(
            lambda: policy.model(
                big["observation.state"], big["observation.goal"], big[OBS_SITUATION_EMBEDDING]
            ),
            repeats,
            3,
        )
        out["forward_b1024_per_s"] = 1024 / s_big
    # Training step (forward + backward + AdamW), batch 256, hindsight H=5, no data loading.
    policy.train()
    tb = batch(256)
    tb["action"] = torch.tensor(_poses(rng, 256 * 5, 11)).reshape(256, 5, 77)
    tb["action_is_pad"] = torch.zeros(256, 5, dtype=torch.bool)
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)

    def step():
        loss, _ = policy.forward(tb)
        opt.zero_grad()
        loss.backward()
        opt.step()

    out["train_step_per_s"] = 256 / _timeit(step, repeats, 3)
    out["paper_ratio_forward_b1"] = PAPER_S_PER_POSE / (out["forward_b1_ms"] / 1e3)
    out["paper_ratio_predict_poses_b1"] = PAPER_S_PER_POSE / (out["predict_poses_b1_ms"] / 1e3)
    out["paper_ratio_b1024"] = PAPER_S_PER_POSE * out["forward_b1024_per_s"]
    return out


_LOG = re.compile(r"step:(\d+).*?updt_s:([\d.]+) data_s:([\d.]+) smp/s:(\d+)")


def build_bench_dataset(root: Path):
    """A synthetic 4-episode x 300-frame (30 fps) HPose-schema dataset (the tests' arm-waving skeleton)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from policy_fixtures import build_tiny_hpose

    return build_tiny_hpose(root, repo_id="local/hpose-bench", episodes=4, frames=300, fps=30)


def bench_lerobot_train(
    root: Path, backbone: str, steps: int, batch_size: int, num_workers: int, threads: int
) -> dict:
    """Run the real lerobot-train CLI on the bench dataset; LeRobot's own per-step timings."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            str(Path(sys.executable).parent / "lerobot-train"),
            "--policy.type=hube",
            f"--policy.backbone={backbone}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--dataset.repo_id=local/hpose-bench",
            f"--dataset.root={root}",
            f"--steps={steps}",
            f"--batch_size={batch_size}",
            f"--num_workers={num_workers}",
            f"--log_freq={max(1, steps // 4)}",
            "--save_checkpoint=false",
            f"--output_dir={Path(tmp) / 'train'}",
            "--wandb.enable=false",
        ]
        env = dict(
            os.environ, HF_HUB_OFFLINE="1", TOKENIZERS_PARALLELISM="false", OMP_NUM_THREADS=str(threads)
        )
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
        wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"lerobot-train failed:\n{(proc.stdout + proc.stderr)[-3000:]}")
    rows = [tuple(float(x) for x in m.groups()) for m in _LOG.finditer(proc.stdout + proc.stderr)]
    if not rows:
        raise RuntimeError("no training log lines found in lerobot-train output")
    last = rows[1:] or rows  # the first window includes start-up (encoder load, first batches)
    updt = statistics.mean(r[1] for r in last)
    data = statistics.mean(r[2] for r in last)
    return {
        "backbone": backbone,
        "batch_size": batch_size,
        "num_workers": num_workers,
        "omp_threads": threads,
        "steps": steps,
        "samples_per_s": batch_size / (updt + data),
        "lerobot_reported_samples_per_s": statistics.mean(r[3] for r in last),
        "data_loading_share": data / (updt + data),
        "update_s": updt,
        "data_s": data,
        "wall_s_including_startup": wall,
    }


def bench_in_memory_train(dataset, backbone: str, steps: int, batch_size: int) -> dict:
    """lerobot_hube.policies.hube.train_fast on the same dataset: same policy, loss and hindsight."""
    from lerobot.policies.factory import make_policy

    from lerobot_hube.policies.hube import HubeConfig
    from lerobot_hube.policies.hube.train_fast import load_hpose_tensors, train_in_memory

    cfg = HubeConfig(device="cpu", backbone=backbone)
    policy = make_policy(cfg, ds_meta=dataset.meta)
    t = time.perf_counter()
    data = load_hpose_tensors(dataset, cfg.hindsight_horizon)
    load_s = time.perf_counter() - t
    train_in_memory(policy, data, steps=5, batch_size=batch_size)  # warm-up, loads the text encoder
    figures = train_in_memory(policy, data, steps=steps, batch_size=batch_size)
    return {
        "backbone": backbone,
        "batch_size": batch_size,
        "steps": steps,
        "samples_per_s": figures["samples_per_s"],
        "dataset_load_s": load_s,
    }


def closed_loop_step(robot: str = "g1", frames: int = 300, repeats: int = 3) -> dict:
    """The whole closed-loop step on ``robot`` (FK -> MLP policy -> two-stage CLIK), against the
    CLIK-only step (the same loop proposing the reference pose itself), in the same run.

    The reference is a feasible smooth joint trajectory's FK (30 fps), so every method tracks the same
    targets; latency does not depend on the weights, so a fresh MLP policy is timed.
    """
    from lerobot_hube.evaluation.rollout import policy_proposer, reference_oracle, run_closed_loop
    from lerobot_hube.policies.hube import HubeConfig, HubePolicy
    from lerobot_hube.robots.clik import TwoStageCLIK, smooth_joint_trajectory
    from lerobot_hube.robots.model import load_robot

    model = load_robot(robot)
    reference = model.keypoint_trajectory(smooth_joint_trajectory(model, frames, np.random.default_rng(0)))
    policy = HubePolicy(HubeConfig(device="cpu", backbone="mlp")).eval()
    task = "You wave at a friend across the street."
    solver = TwoStageCLIK(model)
    step, clik_only, policy_ms, clik_ms = [], [], [], []
    for _ in range(repeats):  # alternate the two loops so a varying load hits both alike
        r = run_closed_loop(policy_proposer(policy), model, reference, task, lookahead=1, solver=solver)
        o = run_closed_loop(reference_oracle(reference, 1), model, reference, task, lookahead=1, solver=solver)
        step.append(r.step_ms)
        policy_ms.append(r.proposer_ms)
        clik_ms.append(r.clik_ms)
        clik_only.append(o.step_ms)
    step_med = float(np.median(np.concatenate(step)))
    clik_only_med = float(np.median(np.concatenate(clik_only)))
    return {
        "robot": robot,
        "frames": frames * repeats,
        "step_ms": step_med,
        "step_p90_ms": float(np.percentile(np.concatenate(step), 90)),
        "policy_ms": float(np.median(np.concatenate(policy_ms))),
        "clik_in_step_ms": float(np.median(np.concatenate(clik_ms))),
        "clik_only_step_ms": clik_only_med,
        "step_vs_clik_only": step_med / clik_only_med,
        "paper_ratio_step": PAPER_S_PER_POSE * 1e3 / step_med,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument(
        "--threads", type=int, default=1, help="torch threads (1 is fastest on a shared 2-core box)"
    )
    ap.add_argument("--skip-train", action="store_true", help="skip the lerobot-train subprocess")
    ap.add_argument("--train-steps", type=int, default=80)
    ap.add_argument("--train-batch-size", type=int, default=256)
    ap.add_argument("--num-workers", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    import lerobot_policy_hube  # noqa: F401

    result: dict = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
            "load_avg_1min": os.getloadavg()[0],
        },
        "paper_s_per_pose": PAPER_S_PER_POSE,
    }
    for backbone in ("mlp", "transformer"):
        r = bench_backbone(backbone, args.repeats)
        result[backbone] = r
        print(
            f"{backbone:12s} forward b1 {r['forward_b1_ms']:.3f} ms (x{r['paper_ratio_forward_b1']:.0f} vs paper), "
            f"select_action {r['select_action_b1_ms']:.3f} ms, predict_poses {r['predict_poses_b1_ms']:.3f} ms, "
            f"b1024 {r['forward_b1024_per_s']:,.0f} poses/s, train step {r['train_step_per_s']:,.0f} samples/s"
        )
    result["mlp_forward_b1_target_ms"] = 0.5
    result["mlp_forward_b1_meets_target"] = result["mlp"]["forward_b1_ms"] <= 0.5
    if not args.skip_train:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp) / "hpose-bench"
            dataset = build_bench_dataset(root)
            m = bench_in_memory_train(dataset, "mlp", args.train_steps * 2, args.train_batch_size)
            result["in_memory_train_mlp"] = m
            t = bench_lerobot_train(
                root, "mlp", args.train_steps, args.train_batch_size, args.num_workers, args.threads
            )
        result["lerobot_train_mlp"] = t
        result["lerobot_train_mlp_meets_5000"] = t["samples_per_s"] >= 5000
        result["in_memory_train_mlp_meets_5000"] = m["samples_per_s"] >= 5000
        result["in_memory_vs_lerobot_train"] = m["samples_per_s"] / t["samples_per_s"]
        print(
            f"lerobot-train mlp: {t['samples_per_s']:,.0f} samples/s (batch {t['batch_size']}, "
            f"workers {t['num_workers']}), data loading {100 * t['data_loading_share']:.0f}% of each step; "
            f"in-memory trainer {m['samples_per_s']:,.0f} samples/s "
            f"(x{result['in_memory_vs_lerobot_train']:.1f}); bare step {result['mlp']['train_step_per_s']:,.0f}"
        )
    cl = result["closed_loop"] = closed_loop_step()
    print(
        f"closed loop  {cl['robot']}: step {cl['step_ms']:.3f} ms median (p90 {cl['step_p90_ms']:.3f}; policy "
        f"{cl['policy_ms']:.3f} + CLIK {cl['clik_in_step_ms']:.3f}), CLIK-only step {cl['clik_only_step_ms']:.3f} ms "
        f"(x{cl['step_vs_clik_only']:.2f}); x{cl['paper_ratio_step']:.0f} faster than the paper's 0.0207 s per pose"
    )
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
