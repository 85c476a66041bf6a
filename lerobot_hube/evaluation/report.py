"""Figures of an evaluation: the metrics table (JSON + text) and pictures (PNG strip, MP4).

Rows are methods (``hube`` and the baselines run through the same closed loop); columns are the
DESIGN metric names. ``executed`` scores what the robot did (FK of the CLIK's joints) against the
reference pose it was meant to reach; ``proposed`` scores the proposer's own output before the CLIK.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lerobot_hube.evaluation.metrics import bone_size_stability, pose_metrics
from lerobot_hube.evaluation.rollout import Rollout

METHOD_TITLES = {
    "hube": "HuBE (policy + two-stage CLIK)",
    "hold": "hold the current pose",
    "goal_ik": "IK to the goal only",
    "ground_truth": "ground truth (CLIK on the reference)",
}


def summarise(rollouts: Sequence[Rollout], body_lengths: dict[str, float]) -> dict:
    """Metrics of one method over many clips (frames pooled)."""
    ref = np.concatenate([r.reference for r in rollouts])
    executed = np.concatenate([r.executed for r in rollouts])
    proposed = np.concatenate([r.proposed for r in rollouts])
    step = np.concatenate([r.step_ms for r in rollouts])
    out = {
        "frames": len(ref),
        "clips": len(rollouts),
        "executed": pose_metrics(executed, ref),
        "proposed": pose_metrics(proposed, ref),
        "bone_size_stability_m": bone_size_stability(proposed, body_lengths),
        "latency_ms": {
            "policy_median": float(np.median(np.concatenate([r.proposer_ms for r in rollouts]))),
            "clik_median": float(np.median(np.concatenate([r.clik_ms for r in rollouts]))),
            "step_median": float(np.median(step)),
            "step_p90": float(np.percentile(step, 90)),
        },
        "clik_converged_share": float(np.mean(np.concatenate([r.clik_converged for r in rollouts]))),
    }
    return out


def machine() -> dict:
    import os

    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "python": platform.python_version()}


def format_table(results: dict[str, dict]) -> str:
    """A fixed-width table of the executed metrics and latencies, one row per method."""
    cols = ["MPJPE E-A", "MPJPE H-S", "MPJOE E-A", "MPJOE H-S"]
    head = f"{'method':<38}" + "".join(f"{c + (' (mm)' if 'PE' in c else ' (rad)'):>18}" for c in cols)
    head += f"{'step (ms)':>12}{'policy (ms)':>13}{'CLIK (ms)':>11}"
    lines = [head, "-" * len(head)]
    for method, res in results.items():
        ex = res["executed"]
        vals = "".join(f"{ex[c] * (1e3 if 'PE' in c else 1.0):>18.3f}" for c in cols)
        lat = res["latency_ms"]
        lines.append(
            f"{METHOD_TITLES.get(method, method):<38}{vals}{lat['step_median']:>12.3f}"
            f"{lat['policy_median']:>13.3f}{lat['clik_median']:>11.3f}"
        )
    return "\n".join(lines)


def write_json(path: str | Path, payload: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, sort_keys=False) + "\n")
    return path


def render_rollout(rollout: Rollout, human: np.ndarray, out_png: str | Path, out_mp4: str | Path | None,
                   fps: int, columns: int = 6, size: tuple[int, int] = (360, 320)) -> list[Path]:
    """A strip (PNG) and a video (MP4) of the robot executing the clip, the human stick figure beside it.

    ``human`` (T, 11, 7) pelvis-local human poses aligned with the rollout's steps; it is drawn
    0.9 m to the robot's right (-y) as keypoint markers in the same scene.
    """
    import mujoco

    from lerobot_hube.robots.mujoco_scene import build_scene
    from lerobot_hube.robots.render import Renderer, save_mp4, save_png

    offset = np.array([0.0, -0.8, 0.0])
    markers = human[: len(rollout.joints) - 1, :, :3] + offset
    scene = build_scene(rollout.robot)
    # A free camera in front of the pair (azimuth 180 deg looks along -x, at the robot's face),
    # aimed between the robot and the human figure, far enough back to frame both.
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = scene.pelvis_to_world((offset / 2)[None])[0]
    camera.distance = 1.2 * scene.height + 0.8
    camera.azimuth, camera.elevation = 180.0, -8.0
    written = []
    with Renderer(scene, size=size, camera=camera) as renderer:
        picks = np.linspace(0, len(markers) - 1, num=min(columns, len(markers))).round().astype(int)
        strip = [renderer.render(rollout.joints[i + 1], markers=markers[i]) for i in picks]
        written.append(save_png(out_png, np.concatenate(strip, axis=1)))
        if out_mp4 is not None:
            frames = renderer.render_trajectory(rollout.joints[1:], markers=markers)
            written.append(save_mp4(out_mp4, frames, fps=fps))
    return written
