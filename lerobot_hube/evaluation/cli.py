"""`hube eval --policy.path=... --robot=NAME`: the closed loop on a robot, with baselines and pictures."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy.path", dest="policy_path", default=None,
                        help="checkpoint: a pretrained_model/ folder, a lerobot-train output folder or a hub repo id "
                             "(omit to run only the baselines)")
    parser.add_argument("--robot", default="g1", help="robot name (see `hube robots list`)")
    parser.add_argument("--dataset.repo_id", dest="repo_id", default="local/hpose-mini", help="HPose dataset repo id")
    parser.add_argument("--dataset.root", dest="root", default=None,
                        help="dataset folder (default: LeRobot's $HF_LEROBOT_HOME/<repo_id>)")
    parser.add_argument("--split", default="test", help="dataset split to evaluate on (train/val/test)")
    parser.add_argument("--lookahead", type=int, default=1,
                        help="the goal is the reference's head and hands this many frames ahead")
    parser.add_argument("--max-clips", type=int, default=None, help="evaluate at most this many clips")
    parser.add_argument("--out", default="outputs/eval", help="folder for metrics.json and the pictures")
    parser.add_argument("--no-render", action="store_true", help="skip the PNG strip and the MP4")


def run(args: argparse.Namespace) -> int:
    from lerobot_hube.evaluation.evaluate import evaluate

    payload = evaluate(
        args.policy_path, args.robot, args.repo_id, args.root, args.out, split=args.split,
        lookahead=args.lookahead, max_clips=args.max_clips, render=not args.no_render,
    )
    print(f"wrote {args.out}/metrics.json" + "".join(f", {args.out}/{p}" for p in payload.get("pictures", [])))
    return 0
