"""`hube eval`: a checkpoint and its baselines through the closed loop on one robot, over a split of
an HPose dataset, with the metrics table, a JSON of the figures, and pictures."""

from __future__ import annotations

import logging
from collections import defaultdict
from pathlib import Path

from tqdm import tqdm

from lerobot_hube.evaluation.references import EvaluationError, load_references
from lerobot_hube.evaluation.report import format_table, machine, render_rollout, summarise, write_json
from lerobot_hube.evaluation.rollout import Rollout, rollout_methods
from lerobot_hube.robots.model import load_robot

METHODS = ("hube", "hold", "goal_ik", "ground_truth")


def load_policy(path: str | Path):
    """A HubePolicy from a ``pretrained_model/`` folder, a training output folder or a hub repo id."""
    from lerobot_hube.policies.hube.modeling_hube import HubePolicy

    p = Path(path)
    if p.is_dir() and not (p / "config.json").is_file():
        candidates = sorted(p.glob("checkpoints/last/pretrained_model")) + sorted(p.glob("**/pretrained_model"))
        if not candidates:
            raise EvaluationError(f"{p} holds no config.json nor a checkpoints/*/pretrained_model folder")
        p = candidates[0]
    policy = HubePolicy.from_pretrained(str(p) if p.exists() else str(path))
    policy.eval()
    return policy


def evaluate(
    policy_path: str | Path | None,
    robot: str,
    repo_id: str,
    root: str | Path | None,
    out_dir: str | Path,
    *,
    split: str = "test",
    lookahead: int = 1,
    max_clips: int | None = None,
    render: bool = True,
    methods: tuple[str, ...] = METHODS,
) -> dict:
    """Run every method on every reference clip; write ``metrics.json`` (+ pictures) into ``out_dir``."""
    out_dir = Path(out_dir)
    model = load_robot(robot)
    policy = load_policy(policy_path) if policy_path is not None else None
    if policy is None:
        methods = tuple(m for m in methods if m != "hube")
    clips = load_references(repo_id, root, model.spec.name, split=split, max_clips=max_clips)
    per_method: dict[str, list[Rollout]] = defaultdict(list)
    for clip in tqdm(clips, desc=f"closed loop on {model.spec.name}", unit="clip"):
        if len(clip.poses) <= lookahead + 1:
            logging.warning("clip %s is too short for lookahead %d: skipped", clip.clip_id, lookahead)
            continue
        runs = rollout_methods(policy, model, clip.poses, clip.task, lookahead=lookahead, clip_id=clip.clip_id, methods=methods)
        for m, r in runs.items():
            per_method[m].append(r)
    lengths = model.body_parameters().bone_lengths
    results = {m: summarise(per_method[m], lengths) for m in methods if per_method.get(m)}
    payload = {
        "robot": model.spec.name,
        "policy": str(policy_path) if policy_path is not None else None,
        "dataset": {"repo_id": repo_id, "split": split, "clips": len(clips)},
        "lookahead_frames": lookahead,
        "methods": results,
        "machine": machine(),
    }
    print(format_table(results))
    write_json(out_dir / "metrics.json", payload)
    if render and per_method:
        lead = "hube" if "hube" in per_method else next(iter(per_method))
        best = per_method[lead][0]
        clip = next(c for c in clips if c.clip_id == best.clip_id)
        written = render_rollout(
            best, clip.human[lookahead:], out_dir / f"{model.spec.name}_{lead}_strip.png",
            out_dir / f"{model.spec.name}_{lead}.mp4", fps=clip.fps,
        )
        payload["pictures"] = [str(p.name) for p in written]
        write_json(out_dir / "metrics.json", payload)
    return payload
