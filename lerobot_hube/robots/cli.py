"""`hube robots ...`: list the supported humanoids, show their body parameters, render a pose.

    hube robots list [--json]                      name, source package, dof, licence, what it supports
    hube robots show NAME [--json]                 bone lengths (m) with their type, rest keypoints
    hube robots render NAME --out FILE.png [--pose rest|zero] [--size 480x480] [--json]

With ``--json`` stdout carries exactly one JSON document (a list for ``list``). Only Pinocchio is
imported for ``list``/``show`` (no torch, no MuJoCo); ``render`` imports MuJoCo.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="robots_command", required=True)
    p = sub.add_parser("list", help="the supported robots: name, source package, dof, licence, supports")
    p.add_argument("--json", action="store_true", help="print one JSON list and nothing else")
    p = sub.add_parser("show", help="body parameters of one robot: every bone length (m) and its type")
    p.add_argument("name", help="robot name (see `hube robots list`)")
    p.add_argument("--json", action="store_true", help="print one JSON object and nothing else")
    p = sub.add_parser("render", help="render one robot pose to a PNG (MuJoCo, offscreen)")
    p.add_argument("name", help="robot name (see `hube robots list`)")
    p.add_argument("--out", required=True, type=Path, help="output .png file")
    p.add_argument(
        "--pose",
        default="rest",
        choices=("rest", "zero"),
        help="rest: the anatomical rest configuration (default); zero: every joint at 0",
    )
    p.add_argument("--size", default="480x480", help="image size WIDTHxHEIGHT in pixels (default 480x480)")
    p.add_argument(
        "--json", action="store_true", help="print one JSON object (path, size, timings) and nothing else"
    )


def run(args: argparse.Namespace) -> int:
    return {"list": _list, "show": _show, "render": _render}[args.robots_command](args)


def robot_summary(name: str) -> dict:
    """One row of `hube robots list`: name, title, package (+version), dof, licence, supports."""
    import importlib.metadata

    from lerobot_hube.robots.model import load_robot
    from lerobot_hube.robots.spec import ALIASES, RobotAssetMissingError, load_spec

    spec = load_spec(name)
    row = {
        "name": spec.name,
        "aliases": sorted(a for a, t in ALIASES.items() if t == spec.name),
        "title": spec.title,
        "package": spec.asset.distribution,
        "package_version": None,
        "model_file": spec.asset.urdf,
        "dof": None,
        "licence": spec.licence,
        "licence_url": spec.licence_url,
        "supports": list(spec.supports),
        "installed": True,
    }
    try:
        row["package_version"] = importlib.metadata.version(spec.asset.distribution)
        row["dof"] = load_robot(spec.name).nq
    except (importlib.metadata.PackageNotFoundError, RobotAssetMissingError):
        row["installed"] = False
    return row


def _list(args: argparse.Namespace) -> int:
    from lerobot_hube.robots.spec import robot_names

    rows = [robot_summary(n) for n in robot_names()]
    if args.json:
        print(json.dumps(rows))
        return 0
    header = ("name", "package", "dof", "licence", "supports")
    table = [
        (
            r["name"] + (f" ({', '.join(r['aliases'])})" if r["aliases"] else ""),
            r["package"] + ("" if r["installed"] else " (not installed)"),
            "?" if r["dof"] is None else str(r["dof"]),
            r["licence"],
            ", ".join(r["supports"]),
        )
        for r in rows
    ]
    widths = [max(len(h), *(len(t[i]) for t in table)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for t in table:
        print("  ".join(c.ljust(w) for c, w in zip(t, widths, strict=True)))
    return 0


def _show(args: argparse.Namespace) -> int:
    from lerobot_hube.robots.model import load_robot

    robot = load_robot(args.name)
    body = robot.body_parameters()
    spec = robot.spec
    out = {
        **body.as_dict(),
        "title": spec.title,
        "package": spec.asset.distribution,
        "model_file": spec.asset.urdf,
        "licence": spec.licence,
        "dof": robot.nq,
        "groups": {g: list(j) for g, j in spec.groups.items()},
        "rest": {k: v for k, v in spec.rest.items()},
        "supports": list(spec.supports),
        "notes": spec.notes,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"{spec.title}  [{spec.name}]  package {spec.asset.distribution}, {robot.nq} dof, licence {spec.licence}"
    )
    print(
        f"supports: {', '.join(spec.supports)};  CLIK groups: "
        + ", ".join(f"{g} {len(j)}" for g, j in spec.groups.items())
    )
    print()
    print(f"{'bone':24s} {'type':9s} {'length (m)':>10s}")
    for b in out["bones"]:
        print(f"{b['bone']:24s} {b['type']:9s} {b['length_m']:10.4f}")
    print()
    print("rest keypoints (pelvis frame, m):")
    for k, v in out["rest_keypoints"].items():
        print(f"  {k:11s} x {v[0]:+.3f}  y {v[1]:+.3f}  z {v[2]:+.3f}")
    if spec.notes:
        print()
        print(spec.notes)
    return 0


def _parse_size(text: str) -> tuple[int, int]:
    from lerobot_hube.robots.spec import RobotUsageError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RobotUsageError(f"--size must be WIDTHxHEIGHT in pixels, e.g. 480x480; got '{text}'") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise RobotUsageError(f"--size must be between 16 and 4096 pixels per side; got {w}x{h}")
    return w, h


def _render(args: argparse.Namespace) -> int:
    from lerobot_hube.robots.model import load_robot
    from lerobot_hube.robots.spec import RobotUsageError

    if args.out.suffix.lower() != ".png":
        raise RobotUsageError(f"--out must be a .png file, got '{args.out}'")
    size = _parse_size(args.size)
    robot = load_robot(args.name)  # unknown names fail here, before MuJoCo is imported

    from lerobot_hube.robots.render import Renderer, save_png

    t0 = time.perf_counter()
    with Renderer(robot, size=size) as renderer:
        t1 = time.perf_counter()
        q = robot.q_rest if args.pose == "rest" else robot.q_from_dict({})
        frame = renderer.render(q)
        t2 = time.perf_counter()
        dropped = renderer.scene.dropped_meshes
    path = save_png(args.out, frame)
    info = {
        "robot": robot.spec.name,
        "pose": args.pose,
        "path": str(path),
        "size": list(size),
        "scene_build_s": round(t1 - t0, 3),
        "render_s": round(t2 - t1, 3),
        "dropped_meshes": len(dropped),
    }
    if args.json:
        print(json.dumps(info))
    else:
        note = f" ({len(dropped)} COLLADA meshes shown as sticks)" if dropped else ""
        print(f"wrote {path} ({size[0]}x{size[1]}, {args.pose} pose){note}")
    return 0
