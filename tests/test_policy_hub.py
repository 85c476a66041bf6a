"""Sharing HuBE policies: ``push_to_hub`` by a direct call and by lerobot-train's flags, then reloading.

The only replacement is the hub's HTTP API at LeRobot's boundary: ``HfApi`` where LeRobot imports it
(``lerobot.policies.pretrained``, ``lerobot.utils.hub``, ``lerobot.common.train_utils``,
``lerobot.datasets.lerobot_dataset``) becomes a local folder "hub", and ``RepoCard.validate`` (which
posts the card to a hard-coded hub URL) is skipped. Everything LeRobot and HuBE write is real.
"""

from __future__ import annotations

import fnmatch
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from policy_fixtures import EPISODES, build_tiny_hpose, episode_states

import lerobot_policy_hube  # noqa: F401
from lerobot_hube import skeleton as sk
from lerobot_hube.policies.hube import HubeConfig, HubePolicy, make_hube_pre_post_processors

torch.set_num_threads(1)


class FolderHub:
    """A stand-in for the hub's HTTP API that stores each repo as a folder under ``root``."""

    def __init__(self, root: Path):
        self.root = root
        self.commits: list[tuple[str, str | None, list[str]]] = []

    def api_class(self):
        hub = self

        class FolderHfApi:
            def __init__(self, *args, **kwargs):
                pass

            def create_repo(self, repo_id, private=None, exist_ok=False, **kwargs):
                (hub.root / repo_id).mkdir(parents=True, exist_ok=True)
                return SimpleNamespace(repo_id=repo_id, url=f"https://huggingface.co/{repo_id}")

            def upload_folder(
                self,
                repo_id,
                folder_path,
                allow_patterns=None,
                ignore_patterns=None,
                commit_message=None,
                **kwargs,
            ):
                allow = [allow_patterns] if isinstance(allow_patterns, str) else allow_patterns
                ignore = [ignore_patterns] if isinstance(ignore_patterns, str) else (ignore_patterns or [])
                uploaded = []
                for f in Path(folder_path).rglob("*"):
                    rel = f.relative_to(folder_path).as_posix()
                    if not f.is_file() or (allow and not any(fnmatch.fnmatch(rel, p) for p in allow)):
                        continue
                    if any(fnmatch.fnmatch(rel, p) for p in ignore):
                        continue
                    dest = hub.root / repo_id / rel
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(f, dest)
                    uploaded.append(rel)
                hub.commits.append((repo_id, commit_message, sorted(uploaded)))
                url = f"https://huggingface.co/{repo_id}"
                return SimpleNamespace(
                    repo_url=SimpleNamespace(url=url), commit_url=f"{url}/commit/0", oid="0"
                )

        return FolderHfApi


@pytest.fixture
def folder_hub(tmp_path, monkeypatch):
    hub = FolderHub(tmp_path / "hub")
    api = hub.api_class()
    for where in (
        "lerobot.policies.pretrained",
        "lerobot.utils.hub",
        "lerobot.common.train_utils",
        "lerobot.datasets.lerobot_dataset",
    ):
        monkeypatch.setattr(f"{where}.HfApi", api)
    from huggingface_hub import RepoCard

    monkeypatch.setattr(RepoCard, "validate", lambda self, repo_type=None: None)
    return hub


def check_reloads(folder: Path, backbone: str) -> HubePolicy:
    policy = HubePolicy.from_pretrained(folder)
    assert policy.config.backbone == backbone
    states = episode_states("l", 0.5, 0.6, 3, 20).reshape(3, 77)
    goals = episode_states("l", 0.5, 0.6, 4, 20)[1:, list(sk.END_EFFECTOR_INDICES)].reshape(3, 21)
    poses = policy.predict_poses(states, goals, EPISODES[1][0])
    assert poses.shape == (3, 11, 7)
    np.testing.assert_allclose(np.linalg.norm(poses[..., 3:], axis=-1), 1.0, atol=1e-5)
    return policy


def test_direct_push_uploads_weights_config_processors_and_card(tmp_path, folder_hub):
    from lerobot.policies.factory import make_policy

    ds = build_tiny_hpose(tmp_path / "ds", episodes=2, frames=20)
    cfg = HubeConfig(device="cpu", backbone="transformer", hindsight_horizon=2)
    policy = make_policy(cfg, ds_meta=ds.meta)
    pre, post = make_hube_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    policy.push_to_hub("someone/hube-direct", preprocessor=pre, postprocessor=post)
    repo = folder_hub.root / "someone/hube-direct"
    files = {p.name for p in repo.iterdir()}
    assert {
        "model.safetensors",
        "config.json",
        "README.md",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    } <= files
    card = (repo / "README.md").read_text()
    for needle in (
        "local/hube-tiny",
        "transformer",
        "sentence-transformers/all-MiniLM-L6-v2",
        "Bodies",
        "pip install lerobot_policy_hube",
    ):
        assert needle in card, needle
    reloaded = check_reloads(repo, "transformer")
    torch.testing.assert_close(reloaded.state_dict(), policy.state_dict())


def test_lerobot_train_push_flags_upload_a_reloadable_policy(tmp_path, folder_hub, monkeypatch):
    """lerobot-train's own main() in this process (so the hub boundary can be replaced)."""
    from lerobot.scripts import lerobot_train

    root = tmp_path / "ds"
    build_tiny_hpose(root, episodes=2, frames=20)
    argv = [
        "lerobot-train",
        "--policy.type=hube",
        "--policy.device=cpu",
        "--policy.push_to_hub=true",
        "--policy.repo_id=someone/hube-trained",
        "--policy.license=cc-by-4.0",
        "--dataset.repo_id=local/hube-tiny",
        f"--dataset.root={root}",
        "--steps=12",
        "--batch_size=8",
        "--num_workers=0",
        "--log_freq=6",
        "--save_freq=12",
        f"--output_dir={tmp_path / 'train'}",
        "--wandb.enable=false",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    lerobot_train.main()
    repo = folder_hub.root / "someone/hube-trained"
    files = {p.name for p in repo.iterdir()}
    assert {
        "model.safetensors",
        "config.json",
        "train_config.json",
        "README.md",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    } <= files
    card = (repo / "README.md").read_text()
    for needle in (
        "local/hube-tiny",
        "`mlp`",
        "all-MiniLM-L6-v2",
        "Bodies",
        "Training metrics",
        "mpjpe_m",
        "cc-by-4.0",
    ):
        assert needle in card, needle
    config = (repo / "config.json").read_text()
    assert str(Path.home()) not in config and str(Path(__file__).resolve().parents[1]) not in config
    check_reloads(repo, "mlp")
