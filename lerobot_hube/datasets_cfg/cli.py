"""`hube dataset ...`: build an HPose LeRobotDataset from a recipe, show an episode, list recipes.

hube dataset build --recipe hpose-mini [--repo-id local/hpose-mini] [--root DIR] [--fps N]
                   [--bodies all|human,g1,h1] [--source DIR] [--workers N]
                   [--push-to-hub --repo-id USER/NAME]
hube dataset show --repo-id local/hpose-mini [--root DIR] --episode N --out clip.png|clip.gif
hube dataset recipes
"""

from __future__ import annotations

import argparse
import sys


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer (number of processes), got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="dataset_command", required=True)
    b = sub.add_parser("build", help="build an HPose LeRobotDataset from a recipe")
    b.add_argument(
        "--recipe", default="hpose-mini", help="recipe name (see `hube dataset recipes`) or a .toml path"
    )
    b.add_argument(
        "--repo-id", default=None, help="dataset repo id (default: the recipe's, e.g. local/hpose-mini)"
    )
    b.add_argument(
        "--root",
        default=None,
        help="output folder (default: $HF_LEROBOT_HOME/<repo-id>, where lerobot-train looks)",
    )
    b.add_argument("--fps", type=int, default=None, help="integer frame rate (default: the recipe's)")
    b.add_argument(
        "--bodies", default=None, help="'all' (human + every robot) or a comma list, e.g. human,g1,h1"
    )
    b.add_argument(
        "--source",
        default=None,
        help="source folder for recipes over user data (HumanML3D, KIT-ML, AMASS, ...)",
    )
    b.add_argument(
        "--push-to-hub",
        action="store_true",
        help="upload with LeRobot's push_to_hub (needs --repo-id USER/NAME)",
    )
    b.add_argument("--private", action="store_true", help="with --push-to-hub: create a private repo")
    b.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        help="processes writing shards of episodes in parallel, merged with LeRobot's aggregate_datasets "
        "(default 1: one process, no merge)",
    )
    b.add_argument("--no-progress", action="store_true", help="no progress bars")
    s = sub.add_parser(
        "show", help="draw an episode as a 3D stick figure over time (human and robot body side by side)"
    )
    s.add_argument("--repo-id", default="local/hpose-mini")
    s.add_argument("--root", default=None)
    s.add_argument("--episode", type=int, default=0)
    s.add_argument("--out", required=True, help="output .png (key frames) or .gif (animation)")
    s.add_argument(
        "--compare-body",
        default=None,
        help="body drawn beside it (default: the human original, or g1 for a human episode)",
    )
    sub.add_parser("recipes", help="list the recipes")


def run(args: argparse.Namespace) -> int:
    if args.dataset_command == "recipes":
        from lerobot_hube.datasets_cfg.export import load_recipe, recipe_names

        for name in recipe_names():
            print(f"{name:12s} {load_recipe(name).description}")
        return 0
    if args.dataset_command == "build":
        from lerobot_hube.datasets_cfg.export import build_dataset, push_dataset

        if args.push_to_hub and (not args.repo_id or args.repo_id.startswith("local/")):
            print(
                "hube: error: --push-to-hub needs --repo-id USER/NAME (a hub repo you can write to)",
                file=sys.stderr,
            )
            return 2
        report = build_dataset(
            args.recipe, repo_id=args.repo_id, root=args.root, fps=args.fps, bodies=args.bodies,
            source_path=args.source, progress=not args.no_progress, workers=args.workers,
        )  # fmt: skip
        print(report.summary())
        if args.push_to_hub:
            push_dataset(report.root, args.repo_id, private=args.private)
            print(f"pushed to https://huggingface.co/datasets/{args.repo_id}")
        return 0
    if args.dataset_command == "show":
        from lerobot_hube.datasets_cfg.show import show_episode

        out = show_episode(
            args.repo_id, args.episode, args.out, root=args.root, compare_body=args.compare_body
        )
        print(f"wrote {out}")
        return 0
    raise AssertionError(args.dataset_command)
