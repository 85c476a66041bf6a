"""End to end through the real ``lerobot-train`` CLI (one subprocess per backbone), then reloading.

Also: LeRobot's plugin discovery finds this project's distribution, and a process without the plugin
cannot load the checkpoint while the checkpoint's card says what to install.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from policy_fixtures import EPISODES, build_tiny_hpose, episode_states

import lerobot_policy_hube  # noqa: F401
from lerobot_hube import skeleton as sk
from lerobot_hube.policies.hube import HubePolicy

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(HF_HUB_OFFLINE="1", TOKENIZERS_PARALLELISM="false", OMP_NUM_THREADS="1", WANDB_MODE="disabled")
    return env


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli") / "hpose-tiny"
    build_tiny_hpose(root, episodes=3, frames=30)
    return root


@pytest.fixture(scope="module")
def trained(tmp_path_factory, dataset_root):
    """Train each backbone once with the real CLI; return {backbone: (pretrained_model dir, log)}."""
    out = {}
    for backbone in ("mlp", "transformer"):
        out_dir = tmp_path_factory.mktemp(f"train-{backbone}") / "run"
        cmd = [
            str(BIN / "lerobot-train"),
            "--policy.type=hube",
            f"--policy.backbone={backbone}",
            "--policy.hindsight_horizon=3",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--dataset.repo_id=local/hube-tiny",
            f"--dataset.root={dataset_root}",
            "--steps=30",
            "--batch_size=16",
            "--num_workers=0",
            "--log_freq=10",
            "--save_freq=30",
            f"--output_dir={out_dir}",
            "--wandb.enable=false",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
        log = proc.stdout + proc.stderr
        assert proc.returncode == 0, log[-4000:]
        out[backbone] = (out_dir / "checkpoints" / "last" / "pretrained_model", log)
    return out


@pytest.mark.parametrize("backbone", ["mlp", "transformer"])
def test_lerobot_train_cli_trains_saves_and_reloads(trained, backbone):
    folder, log = trained[backbone]
    assert "mpjpe_m:" in log and "step:30" in log, log[-2000:]
    files = {p.name for p in folder.iterdir()}
    assert {
        "model.safetensors",
        "config.json",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    } <= files
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["type"] == "hube" and cfg["backbone"] == backbone and cfg["hindsight_horizon"] == 3
    policy = HubePolicy.from_pretrained(folder)
    states = episode_states("both", 1.5, -0.4, 5, 20).reshape(5, 77)
    goals = episode_states("both", 1.5, -0.4, 6, 20)[1:, list(sk.END_EFFECTOR_INDICES)].reshape(5, 21)
    # select_action on a raw batch dict, through the checkpoint's own processors.
    pre, post = policy.processors()
    batch = {
        "observation.state": torch.tensor(states, dtype=torch.float32),
        "observation.goal": torch.tensor(goals, dtype=torch.float32),
        "task": [EPISODES[2][0]] * 5,
    }
    action = post(policy.select_action(pre(batch)))
    poses = action.reshape(5, 11, 7).numpy()
    np.testing.assert_allclose(np.linalg.norm(poses[..., 3:], axis=-1), 1.0, atol=1e-5)
    assert np.isfinite(poses).all()
    np.testing.assert_allclose(policy.predict_poses(states, goals, EPISODES[2][0]), poses, atol=1e-6)


def test_plugin_discovery_and_missing_plugin_message(trained):
    """A fresh Python process: without the plugin LeRobot cannot load the checkpoint (its error names the
    type 'hube', the checkpoint's README says what to install); LeRobot's own discovery then finds it."""
    folder, _ = trained["mlp"]
    script = f"""
import sys
from lerobot.configs.policies import PreTrainedConfig
try:
    PreTrainedConfig.from_pretrained({str(folder)!r})
except ValueError as exc:
    print("WITHOUT_PLUGIN:", exc)
assert "lerobot_policy_hube" not in sys.modules
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
assert "lerobot_policy_hube" in sys.modules, "discovery did not import the plugin"
print("WITH_PLUGIN:", PreTrainedConfig.from_pretrained({str(folder)!r}).type)
"""
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=_env(), timeout=180
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "WITHOUT_PLUGIN: Policy type 'hube'" in proc.stdout and "not registered" in proc.stdout, (
        proc.stdout
    )
    assert "WITH_PLUGIN: hube" in proc.stdout
    assert "pip install lerobot_policy_hube" in (folder / "README.md").read_text()
