"""`make demo`: the whole chain on the embedded default, offline, on the CPU.

1. build HPose-mini (real DeepMimic + DART C3D clips, bone-scaled to every robot) as a LeRobotDataset;
2. train HuBE with the real ``lerobot-train`` CLI on the dataset's train split;
3. run the closed loop on a robot (G1 by default) for the test split, beside the baselines;
4. print the metrics table and write, under ``outputs/demo/``: the dataset, the checkpoint
   (``train/checkpoints/last/pretrained_model``), ``metrics.json``, a PNG strip and an MP4.

``python -m lerobot_hube.demo --help`` lists the knobs (robot, backbone, steps, output folder).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO_ID = "local/hpose-mini"


def train_episodes(root: Path, split: str = "train") -> list[int]:
    """Episode indices of ``split`` in a built HPose dataset (every body)."""
    from lerobot_hube.datasets_cfg.export import read_provenance

    return [p["episode_index"] for p in read_provenance(root) if p["split"] == split]


def train_command(dataset_root: Path, output_dir: Path, episodes: list[int], *, backbone: str, steps: int,
                  batch_size: int, seed: int) -> list[str]:
    """The ``lerobot-train`` command line the demo runs (printed so it can be rerun by hand)."""
    lerobot_train = shutil.which("lerobot-train") or str(Path(sys.executable).parent / "lerobot-train")
    return [
        lerobot_train,
        "--policy.type=hube",
        f"--policy.backbone={backbone}",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={dataset_root}",
        f"--dataset.episodes=[{','.join(str(e) for e in episodes)}]",
        f"--output_dir={output_dir}",
        f"--steps={steps}",
        f"--batch_size={batch_size}",
        f"--save_freq={steps}",
        f"--log_freq={max(steps // 10, 1)}",
        "--num_workers=0",
        f"--seed={seed}",
        "--wandb.enable=false",
    ]


def compare_to_hold(methods: dict) -> dict:
    """The issue's acceptance check, recorded in metrics.json: HuBE beats "hold the current pose" on
    H-S MPJPE (human-likeness of the whole pose) and on E-A MPJPE (reaching the goal)."""
    out = {}
    for name in ("MPJPE H-S", "MPJPE E-A"):
        hube, hold = methods["hube"]["executed"][name], methods["hold"]["executed"][name]
        out[name] = {"hube": hube, "hold": hold, "better": hube < hold}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lerobot_hube.demo", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="outputs/demo", help="output folder (replaced on each run)")
    parser.add_argument("--robot", default="g1", help="robot for the closed loop (see `hube robots list`)")
    parser.add_argument("--backbone", default="mlp", choices=("mlp", "transformer"))
    parser.add_argument("--steps", type=int, default=600, help="lerobot-train steps (600 x 256 samples: about 5 min on 2 cores)")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lookahead", type=int, default=3, help="goal = reference head and hands this many frames ahead")
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args(argv)

    from lerobot_hube.datasets_cfg.export import build_dataset
    from lerobot_hube.evaluation.evaluate import evaluate

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print("== 1/3 building HPose-mini", flush=True)
    report = build_dataset("hpose-mini", repo_id=REPO_ID, root=out / "dataset")
    print(report.summary(), flush=True)

    print("== 2/3 training HuBE with lerobot-train", flush=True)
    train_dir = out / "train"
    if train_dir.exists():
        shutil.rmtree(train_dir)  # lerobot-train refuses an existing output_dir without --resume
    cmd = train_command(out / "dataset", train_dir, train_episodes(out / "dataset"), backbone=args.backbone,
                        steps=args.steps, batch_size=args.batch_size, seed=args.seed)
    shown = [c if not c.startswith("--dataset.episodes=") else "--dataset.episodes=[<train split>]" for c in cmd]
    print("$ " + " ".join(shown), flush=True)
    subprocess.run(cmd, check=True)
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"

    print(f"== 3/3 closed loop on {args.robot} (test split, goal {args.lookahead} frames ahead)", flush=True)
    payload = evaluate(checkpoint, args.robot, REPO_ID, out / "dataset", out, split="test", lookahead=args.lookahead)
    payload["checkpoint"] = str(checkpoint.relative_to(out))
    payload["train"] = {"backbone": args.backbone, "steps": args.steps, "batch_size": args.batch_size, "seed": args.seed}
    payload["demo_seconds"] = round(time.perf_counter() - t0, 1)
    payload["hube_vs_hold"] = verdict = compare_to_hold(payload["methods"])
    print("\nHuBE against holding the current pose (executed poses, test split): " + ", ".join(
        f"{name} {v['hube'] * scale:.1f} vs {v['hold'] * scale:.1f} {unit} ({'better' if v['better'] else 'WORSE'})"
        for name, v in verdict.items()
        for scale, unit in [((1e3, "mm") if "MPJPE" in name else (1.0, "rad"))]
    ))
    (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n")
    print(f"\nwrote {out}/: dataset/, {payload['checkpoint']}/, metrics.json, "
          + ", ".join(payload.get("pictures", [])) + f"  ({payload['demo_seconds']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
