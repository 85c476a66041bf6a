"""In-memory training of a HuBE policy: the same policy, loss, hindsight sampling and processors as
``lerobot-train``, without LeRobot's per-item dataset reads.

HPose datasets are small (77 + 21 + 77 floats per frame), so the whole dataset fits in memory as
tensors. ``lerobot-train`` reads every sample through ``LeRobotDataset.__getitem__`` (about 1-2 ms per
item on this CPU: >85% of each step for the MLP); here a batch is a tensor gather, and each distinct
situation sentence is embedded once. The result is a LeRobot ``pretrained_model/`` folder (config,
weights, processors, card) that ``HubePolicy.from_pretrained`` and ``--policy.path`` load like any other.

Hindsight (Eq. 4) reads the futures exactly as ``action_delta_indices`` does: column j of the future
table is the action of frame t+j of the same episode (s_{t+1+j}); columns past the episode's end are
clamped to its last frame and flagged as padding.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from .configuration_hube import OBS_GOAL, OBS_SITUATION_EMBEDDING, HubeConfig
from .modeling_hube import HubePolicy
from .text_encoder import get_text_encoder


@dataclass
class HposeTensors:
    """A whole HPose LeRobotDataset in memory: per-frame tensors and the episode-aware future table."""

    state: torch.Tensor  # (N, 77)
    goal: torch.Tensor  # (N, 21)
    action: torch.Tensor  # (N, 77)
    future: torch.Tensor  # (N, H) frame indices t+j within the episode (clamped)
    future_is_pad: torch.Tensor  # (N, H) True where t+j is past the episode's end
    task_index: torch.Tensor  # (N,)
    tasks: list[str]  # task_index -> sentence


def future_table(episode_index: torch.Tensor, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(index (N,H), is_pad (N,H))``: frame t+j if it is in t's episode, else the episode's last frame (padded).

    Frames of one episode must be contiguous and in order (LeRobotDataset's layout).
    """
    n = episode_index.shape[0]
    t = torch.arange(n)
    # Last frame index of each frame's episode.
    change = torch.ones(n, dtype=torch.bool)
    change[:-1] = episode_index[1:] != episode_index[:-1]
    ends = t[change]
    last = ends[torch.searchsorted(ends, t)]
    idx = t[:, None] + torch.arange(horizon)[None, :]
    pad = idx > last[:, None]
    return torch.minimum(idx, last[:, None]), pad


def load_hpose_tensors(dataset: Any, horizon: int) -> HposeTensors:
    """Read a LeRobotDataset (HPose schema) into memory; ``horizon`` = the config's hindsight H."""
    cols = dataset.hf_dataset.with_format("torch")[:]
    for key in ("observation.state", OBS_GOAL, "action"):
        if key not in cols:
            raise ValueError(f"dataset {dataset.repo_id} has no {key!r}: build it with `hube dataset build`")
    tasks_df = dataset.meta.tasks
    tasks = [""] * len(tasks_df)
    for text, row in tasks_df.iterrows():
        tasks[int(row["task_index"])] = str(text)
    future, pad = future_table(cols["episode_index"], horizon)
    return HposeTensors(
        state=cols["observation.state"].float(),
        goal=cols[OBS_GOAL].float(),
        action=cols["action"].float(),
        future=future,
        future_is_pad=pad,
        task_index=cols["task_index"].long(),
        tasks=tasks,
    )


def train_in_memory(
    policy: HubePolicy,
    data: HposeTensors,
    *,
    steps: int,
    batch_size: int = 256,
    lr: float | None = None,
    seed: int = 1000,
    log_every: int = 0,
) -> dict[str, float]:
    """Train ``policy`` with AdamW (the config's preset) for ``steps`` batches; return the run's figures.

    Returns the last moving-average metrics plus ``samples_per_s`` (training loop only).
    """
    cfg: HubeConfig = policy.config
    device = torch.device(cfg.device or "cpu")
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    emb_table = None
    if cfg.use_situation:
        encoder = get_text_encoder(cfg.text_encoder, device=device, max_length=cfg.text_max_length)
        emb_table = encoder.embed(data.tasks)
    tensors = {
        k: getattr(data, k).to(device)
        for k in ("state", "goal", "action", "future", "future_is_pad", "task_index")
    }
    preset = cfg.get_optimizer_preset()
    opt = torch.optim.AdamW(
        policy.parameters(),
        lr=lr or preset.lr,
        weight_decay=preset.weight_decay,
        betas=preset.betas,
        eps=preset.eps,
    )
    policy.to(device).train()
    n = tensors["state"].shape[0]
    t0 = time.perf_counter()
    for step in range(1, steps + 1):
        idx = torch.randint(n, (batch_size,), generator=gen).to(device)
        batch = {
            "observation.state": tensors["state"][idx],
            OBS_GOAL: tensors["goal"][idx],
            "action": tensors["action"][tensors["future"][idx]],
            "action_is_pad": tensors["future_is_pad"][idx],
        }
        if emb_table is not None:
            batch[OBS_SITUATION_EMBEDDING] = emb_table[tensors["task_index"][idx]]
        loss, metrics = policy.forward(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if preset.grad_clip_norm and preset.grad_clip_norm > 0:
            torch.nn.utils.clip_grad_norm_(policy.parameters(), preset.grad_clip_norm)
        opt.step()
        if log_every and step % log_every == 0:
            logging.info(
                "step %d loss %.4f mpjpe %.4f m mpjoe %.4f rad",
                step,
                float(loss),
                metrics["mpjpe_m"],
                metrics["mpjoe_rad"],
            )
    elapsed = time.perf_counter() - t0
    policy.eval()
    out = dict(policy._run_metrics)
    out["samples_per_s"] = steps * batch_size / elapsed if elapsed > 0 else math.inf
    out["steps"] = float(steps)
    return out


def save_checkpoint(policy: HubePolicy, folder: str | Path, dataset_stats: dict | None = None) -> Path:
    """Write a LeRobot ``pretrained_model/``-style folder: config, weights, card and both processors."""
    from .processor_hube import make_hube_pre_post_processors

    folder = Path(folder)
    policy.save_pretrained(folder)
    pre, post = make_hube_pre_post_processors(policy.config, dataset_stats=dataset_stats)
    pre.save_pretrained(folder)
    post.save_pretrained(folder)
    return folder
