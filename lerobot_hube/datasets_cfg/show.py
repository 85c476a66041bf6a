"""Draw an HPose episode: 3D stick figures over time, the episode's body beside another body.

``.png``: a strip of key frames (rows = bodies, columns = times); ``.gif``: an animation with both
bodies side by side. The comparison body is the same clip on another body of the same dataset (the
human original for a robot episode, a robot for a human episode), so a person can see both the
motion and what bone scaling did to it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_hube.datasets_cfg.clips import DatasetError
from lerobot_hube.skeleton import BONE_INDEX_PAIRS, BONES, NUM_KEYPOINTS, BoneType, quat_to_matrix

_COLOURS = {"l_": "tab:blue", "r_": "tab:red"}
_AXIS_LEN = 0.06  # m, length of the drawn orientation axes on end-effectors


def _load_episode_poses(ds, episode: int) -> np.ndarray:
    ep = ds.meta.episodes[episode]
    start, stop = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
    state = np.asarray(ds.hf_dataset.select(range(start, stop))["observation.state"], dtype=np.float64)
    last = np.asarray(ds.hf_dataset[stop - 1]["action"], dtype=np.float64)
    return np.concatenate((state, last[None]), axis=0).reshape(-1, NUM_KEYPOINTS, 7)


def _draw(ax, poses: np.ndarray, title: str, limits: tuple[np.ndarray, np.ndarray]) -> None:
    ax.cla()
    pos = poses[:, :3]
    for b, (p, c) in zip(BONES, BONE_INDEX_PAIRS, strict=True):
        if b.type is BoneType.ZERO:
            continue
        colour = next((v for k, v in _COLOURS.items() if b.child.startswith(k)), "k")
        style = "--" if b.type is BoneType.FLOATING else "-"
        ax.plot(*np.stack((pos[p], pos[c])).T, style, color=colour, lw=2)
    ax.scatter(*pos.T, s=10, c="k")
    for k in (2, 6, 10):  # head, l_hand, r_hand: show the orientation too
        r = quat_to_matrix(poses[k, 3:])
        for axis, col in zip(range(3), ("r", "g", "b"), strict=True):
            ax.plot(*np.stack((pos[k], pos[k] + _AXIS_LEN * r[:, axis])).T, color=col, lw=1)
    lo, hi = limits
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.view_init(elev=15, azim=-60)


def show_episode(
    repo_id: str,
    episode: int,
    out: str | Path,
    root: str | Path | None = None,
    compare_body: str | None = None,
    frames: int = 6,
) -> Path:
    """Render episode ``episode`` of a built HPose dataset (and the same clip on another body) to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hube.datasets_cfg.export import _default_root, read_provenance

    out = Path(out)
    if out.suffix.lower() not in (".png", ".gif"):
        raise DatasetError(f"--out must end in .png or .gif, got {out.name}")
    root = Path(root) if root else _default_root(repo_id)
    ds = LeRobotDataset(repo_id, root=root)
    prov = read_provenance(root)
    if not 0 <= episode < len(prov):
        raise DatasetError(f"episode {episode} out of range: {root} has episodes 0..{len(prov) - 1}")
    me = prov[episode]
    others = [r for r in prov if r["clip_id"] == me["clip_id"] and r["episode_index"] != episode]
    want = compare_body or ("human" if me["body"] != "human" else "g1")
    other = next((r for r in others if r["body"] == want), others[0] if others else None)
    shown = [(me, _load_episode_poses(ds, episode))]
    if other is not None:
        shown.append((other, _load_episode_poses(ds, other["episode_index"])))
    allpos = np.concatenate([p[..., :3].reshape(-1, 3) for _, p in shown])
    lo, hi = allpos.min(0) - 0.1, allpos.max(0) + 0.1
    out.parent.mkdir(parents=True, exist_ok=True)
    fps = me["fps"]
    if out.suffix.lower() == ".png":
        t_idx = np.linspace(0, len(shown[0][1]) - 1, frames).round().astype(int)
        fig = plt.figure(figsize=(2.6 * frames, 2.8 * len(shown)))
        for row, (meta, poses) in enumerate(shown):
            for col, t in enumerate(t_idx):
                ax = fig.add_subplot(len(shown), frames, row * frames + col + 1, projection="3d")
                _draw(ax, poses[t], f"{meta['body']}  t={t / fps:.2f}s", (lo, hi))
        fig.suptitle(f"episode {episode}: {me['clip_id']} - {me['task']}", fontsize=9)
        fig.tight_layout()
        fig.savefig(out, dpi=80)
        plt.close(fig)
        return out
    import imageio.v2 as imageio

    fig = plt.figure(figsize=(4 * len(shown), 4.2))
    axes = [fig.add_subplot(1, len(shown), i + 1, projection="3d") for i in range(len(shown))]
    images = []
    n = min(len(p) for _, p in shown)
    for t in range(0, n, max(1, round(fps / 15))):  # ~15 frames per second of motion
        for ax, (meta, poses) in zip(axes, shown, strict=True):
            _draw(ax, poses[t], f"{meta['body']}  t={t / fps:.2f}s", (lo, hi))
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    imageio.mimsave(out, images, duration=1000 / 15, loop=0)
    return out
