"""Pre/post-processing pipelines of the HuBE policy (LeRobot's naming convention:
``make_hube_pre_post_processors`` in ``processor_hube``).

Preprocessor: rename -> add batch dim -> device -> normalise (identity for poses: the model makes them
relative to the pelvis itself) -> :class:`HubeSituationEmbeddingStep` (``task`` sentences -> frozen
encoder embeddings, cached per text). Postprocessor: unnormalise (identity) -> CPU.

Every step saved here is registered in :class:`ProcessorStepRegistry` when this module is imported;
the ``lerobot_policy_hube`` discovery hook imports it, so ``PolicyProcessorPipeline.from_pretrained``
finds the step after plugin discovery.
"""

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, ProcessorStep, ProcessorStepRegistry
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines
from lerobot.utils.constants import OBS_STATE

from .configuration_hube import OBS_SITUATION_EMBEDDING, HubeConfig
from .text_encoder import DEFAULT_TEXT_ENCODER, TextEncoderError, get_text_encoder

SITUATION_STEP_NAME = "hube_situation_embedding"


@ProcessorStepRegistry.register(name=SITUATION_STEP_NAME)
@dataclass
class HubeSituationEmbeddingStep(ProcessorStep):
    """Embed the situation sentences (``complementary_data["task"]``) with a frozen sentence encoder.

    Adds ``observation.situation_embedding`` ``(B, embedding_dim)`` (unit vectors) on the device of
    ``observation.state``. Only the encoder *name* is saved; the encoder itself is loaded once per
    process on first use and each distinct sentence is encoded once (see :mod:`.text_encoder`).
    A single sentence with a batch of B states is broadcast to all B.

    Runs under ``torch.no_grad()`` (not ``inference_mode``: training reuses the tensors in autograd).
    """

    text_encoder: str = DEFAULT_TEXT_ENCODER
    embedding_dim: int = 384
    max_length: int = 64
    task_key: str = "task"

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        obs = transition.get(TransitionKey.OBSERVATION)
        if not isinstance(obs, dict):
            raise ValueError("HuBE preprocessing needs an observation dict with 'observation.state'")
        comp = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        task = comp.get(self.task_key)
        if task is None:
            raise TextEncoderError(
                f"HuBE needs the situation sentence in batch[{self.task_key!r}] (a string or a list of strings, "
                "one per sample); train with --policy.use_situation=false to drop it"
            )
        emb = self.embed(task, obs.get(OBS_STATE))
        new_obs = dict(obs)
        new_obs[OBS_SITUATION_EMBEDDING] = emb
        new = transition.copy()
        new[TransitionKey.OBSERVATION] = new_obs
        return new

    def embed(self, task: str | list[str], state: torch.Tensor | None) -> torch.Tensor:
        """``(B, embedding_dim)`` embeddings of ``task`` on the device of ``state`` (B from ``state``)."""
        texts = [task] if isinstance(task, str) else list(task)
        device = state.device if isinstance(state, torch.Tensor) else torch.device("cpu")
        batch = state.shape[0] if isinstance(state, torch.Tensor) and state.ndim >= 2 else len(texts)
        if len(texts) == 1 and batch > 1:
            texts = texts * batch
        if len(texts) != batch:
            raise TextEncoderError(
                f"got {len(texts)} situation texts for a batch of {batch} states: give one per sample"
            )
        encoder = get_text_encoder(self.text_encoder, device=device, max_length=self.max_length)
        if encoder.dim != self.embedding_dim:
            raise TextEncoderError(
                f"text encoder {self.text_encoder!r} gives {encoder.dim}-d embeddings but the policy expects "
                f"{self.embedding_dim}: set --policy.text_embedding_dim={encoder.dim}"
            )
        with torch.no_grad():
            return encoder.embed(texts)

    def get_config(self) -> dict[str, Any]:
        return {
            "text_encoder": self.text_encoder,
            "embedding_dim": self.embedding_dim,
            "max_length": self.max_length,
            "task_key": self.task_key,
        }

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        features[PipelineFeatureType.OBSERVATION][OBS_SITUATION_EMBEDDING] = PolicyFeature(
            type=FeatureType.LANGUAGE, shape=(self.embedding_dim,)
        )
        return features


def make_hube_pre_post_processors(
    config: HubeConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The HuBE pipeline pair (see the module docstring for the step order)."""
    s = make_default_policy_processor_steps(config, dataset_stats)
    input_steps: list[ProcessorStep] = [s.rename_observations, s.add_batch_dim, s.to_device, s.normalize]
    if config.use_situation:
        input_steps.append(
            HubeSituationEmbeddingStep(
                text_encoder=config.text_encoder,
                embedding_dim=config.text_embedding_dim,
                max_length=config.text_max_length,
            )
        )
    return make_policy_processor_pipelines(input_steps=input_steps, output_steps=[s.unnormalize, s.to_cpu])
