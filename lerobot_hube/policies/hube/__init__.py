"""The HuBE policy as a LeRobot plugin: ``--policy.type=hube``.

Importing this package registers :class:`HubeConfig` (type ``hube``) and the processor step
``hube_situation_embedding``; the modeling module (torch network) loads with it.

Load a checkpoint and predict poses for a batch::

    from lerobot_hube.policies.hube import HubePolicy
    policy = HubePolicy.from_pretrained("outputs/train/hube/checkpoints/last/pretrained_model")
    poses = policy.predict_poses(state, goal, ["a person waves hello to a friend"] * len(state))  # (B, 11, 7)

Train with ``lerobot-train --policy.type=hube ...``, or in memory (same policy, loss and checkpoint
format, without LeRobot's per-item dataset reads) with :mod:`.train_fast`.
"""

from .configuration_hube import OBS_GOAL, OBS_SITUATION_EMBEDDING, HubeConfig
from .modeling_hube import HubeInputError, HubeNet, HubePolicy, sample_hindsight_indices
from .processor_hube import HubeSituationEmbeddingStep, make_hube_pre_post_processors
from .text_encoder import DEFAULT_TEXT_ENCODER, TextEncoderError

__all__ = [
    "DEFAULT_TEXT_ENCODER",
    "OBS_GOAL",
    "OBS_SITUATION_EMBEDDING",
    "HubeConfig",
    "HubeInputError",
    "HubeNet",
    "HubePolicy",
    "HubeSituationEmbeddingStep",
    "TextEncoderError",
    "make_hube_pre_post_processors",
    "sample_hindsight_indices",
]
