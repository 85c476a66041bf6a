"""`hube` command line: one subcommand per room (robots, dataset, eval).

Each room keeps its own arguments in a ``cli`` module with ``add_arguments(parser)`` and
``run(args) -> int``; those modules import their heavy dependencies (torch, LeRobot) only inside
``run`` so that ``hube --help`` and ``hube robots list`` stay fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "robots": ("lerobot_hube.robots.cli", "humanoid robot models: list, show body parameters, render"),
    "dataset": ("lerobot_hube.datasets_cfg.cli", "HPose datasets: build, show"),
    "eval": ("lerobot_hube.evaluation.cli", "closed-loop evaluation of a HuBE policy on a robot"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hube", description="HuBE: human-like behaviour execution for humanoids")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue  # a room that is not built yet
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        from lerobot_hube.errors import user_errors

        if isinstance(exc, user_errors()):
            print(f"hube: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
