"""HuBE policy: the network (:class:`HubeNet`) and its LeRobot wrapper (:class:`HubePolicy`).

No ``from __future__ import annotations`` in this module: LeRobot's policy tests compare the run-time
annotation of ``config`` in ``HubePolicy.__init__`` with the config class.

Maths (paper arXiv 2508.19002, Eq. 3-4), per sample:
    ref = s_t[pelvis]                       the current pelvis pose (position m, quaternion xyzw)
    ŝ = ref⁻¹·s_t, ĝ = ref⁻¹·g              every pose relative to the current pelvis (canonicalisation)
    v = MLP(ŝ ⊕ ĝ) ⊕ MLP(E(l))              input alignment (E = frozen sentence encoder)
    Δ = head(backbone(v))                   (11, 7): position change (× position_scale m) and quaternion change
    p̂ = p(ŝ) + Δp,  q̂ = normalise(q(ŝ) + Δq)   residual over the current pose (predict_residual)
    output = ref · (p̂, q̂)                   mapped back to the frame the state was given in
Because the network only ever sees poses relative to the current pelvis, a rigid transform of the
episode frame changes nothing but that last mapping: outputs are equivariant to it.

Hindsight training (Eq. 4): with ``action`` = (s_{t+1}, ..., s_{t+H}) and ``action_is_pad`` from
LeRobot's ``action_delta_indices``, each sample draws k ~ U{1..H} among its non-padded frames and
trains on goal = end-effectors(s_{t+k}), target = s_{t+k}.
"""

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn
from torch.nn import functional as F

from lerobot_hube.skeleton import (
    END_EFFECTOR_INDICES,
    GOAL_DIM,
    KEYPOINT_INDEX,
    NUM_KEYPOINTS,
    OBSERVATION_GROUPS,
    POSE_DIM,
    STATE_DIM,
)

from .configuration_hube import OBS_GOAL, OBS_SITUATION_EMBEDDING, HubeConfig
from .geometry import (
    FRAME_BASIS,
    FRAME_BASIS_64,
    QUAT_FLIP,
    canonical_pose_signs,
    chordal_distance,
    frame_block,
    geodesic_angle,
    local_from_world,
    normalize_pose_quats,
    quat_normalize,
)

PLUGIN_DISTRIBUTION = "lerobot_policy_hube"
INSTALL_HINT = (
    f"this is a HuBE policy (config type 'hube'): install the LeRobot plugin with `pip install {PLUGIN_DISTRIBUTION}` "
    "(or `pip install -e .` in a clone of lerobot-hube); LeRobot's CLIs then discover it, and Python code can "
    "`import lerobot_policy_hube` first"
)
_EE = list(END_EFFECTOR_INDICES)


class HubeInputError(ValueError):
    """A batch given to the HuBE policy has missing keys, wrong shapes or non-finite values."""


def visible_keypoints(masked_groups: list[str]) -> Tensor:
    """(11,) float mask: 0 for keypoints of the masked observation groups, 1 otherwise."""
    mask = torch.ones(NUM_KEYPOINTS)
    for group in masked_groups:
        for kp in OBSERVATION_GROUPS[group]:
            mask[KEYPOINT_INDEX[kp]] = 0.0
    return mask


def sample_hindsight_indices(action_is_pad: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Per sample, an index i = k-1 drawn uniformly among the non-padded columns of ``action_is_pad`` (B, H).

    A row with every column padded (cannot happen with HPose, whose first future frame always exists)
    falls back to column 0.
    """
    weights = (~action_is_pad).float()
    empty = weights.sum(1) == 0
    if bool(empty.any()):
        weights[empty, 0] = 1.0
    return torch.multinomial(weights, 1, generator=generator).squeeze(1)


def _run_mlp(mlp: nn.Sequential, h: Tensor, training: bool) -> Tensor:
    """``mlp(h)`` for the Linear/ReLU/Dropout stacks of :func:`_mlp`, one functional call per layer
    (the same kernels, without nn.Module call overhead: the closed loop runs batch 1)."""
    for layer in mlp:
        if isinstance(layer, nn.Linear):
            h = F.linear(h, layer.weight, layer.bias)
        elif isinstance(layer, nn.ReLU):
            h = torch.relu(h)
        elif isinstance(layer, nn.Dropout):
            h = F.dropout(h, layer.p, training)
        else:  # not built by _mlp: run the module itself
            h = layer(h)
    return h


def _mlp(sizes: list[int], dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class HubeNet(nn.Module):
    """The plain network: ``(state (B,77), goal (B,21), text embedding (B,E) | None) -> poses``.

    :meth:`forward` returns ``(world (B,11,7), local (B,11,7), frame)``: the predicted poses in the
    input frame, the same relative to the current pelvis, and that pelvis frame ``(p0, R, L)`` (see
    :meth:`to_local`) so targets can be compared in it.
    """

    def __init__(self, config: HubeConfig):
        super().__init__()
        self.config = config
        c = config
        vis = visible_keypoints(c.masked_observation_groups)
        n_in = NUM_KEYPOINTS + len(_EE)
        # Input mask over the 14 input poses (11 state keypoints, then 3 goal poses, never masked).
        self.register_buffer(
            "input_mask", torch.cat((vis, torch.ones(len(_EE))))[None, :, None], persistent=False
        )
        self.register_buffer("visible", vis[None, :, None], persistent=False)
        self.register_buffer("ee_index", torch.tensor(_EE), persistent=False)
        # Residual base of hidden keypoints: position 0, identity rotation.
        identity = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        self.register_buffer("hidden_base", ((1.0 - vis)[:, None] * identity)[None], persistent=False)
        self.register_buffer(
            "identity_base", identity.expand(1, NUM_KEYPOINTS, POSE_DIM).clone(), persistent=False
        )
        self.register_buffer(
            "input_scale", torch.tensor([1.0 / c.position_scale] * 3 + [1.0] * 4), persistent=False
        )
        # Network units of the output: residual steps are small (cm, a few degrees), absolute poses are not.
        out_scale = (
            [c.residual_position_scale] * 3 + [c.residual_rotation_scale] * 4
            if c.predict_residual
            else [c.position_scale] * 3 + [1.0] * 4
        )
        self.register_buffer("output_scale", torch.tensor(out_scale), persistent=False)
        # Hot-path forms of the same constants (non-persistent: the state_dict is unchanged).
        # input_scale * input_mask in one factor (exact: the mask is 0/1).
        self.register_buffer("input_weight", self.input_scale * self.input_mask, persistent=False)
        # Residual base = local_in[:, base_index] * base_visible + base_hidden: each keypoint's own
        # local pose, except the end-effectors (their goal poses, rows 11..13) and hidden keypoints
        # (the identity); the same values as masking and then overwriting the end-effector rows.
        base_index = torch.arange(NUM_KEYPOINTS)
        base_index[_EE] = torch.arange(NUM_KEYPOINTS, NUM_KEYPOINTS + len(_EE))
        base_visible, base_hidden = self.visible.clone(), self.hidden_base.clone()
        base_visible[:, _EE], base_hidden[:, _EE] = 1.0, 0.0
        self.register_buffer("base_index", base_index, persistent=False)
        self.register_buffer("base_visible", base_visible, persistent=False)
        self.register_buffer("base_hidden", base_hidden, persistent=False)
        self.register_buffer("frame_basis", FRAME_BASIS.clone(), persistent=False)
        self.register_buffer("quat_flip", QUAT_FLIP.clone(), persistent=False)
        self.state_goal_mlp = _mlp([n_in * POSE_DIM, c.input_dim, c.input_dim])
        self.text_mlp = _mlp([c.text_embedding_dim, c.text_dim, c.text_dim]) if c.use_situation else None
        v_dim = c.input_dim + (c.text_dim if c.use_situation else 0)
        if c.backbone == "mlp":
            self.backbone = _mlp([v_dim] + [c.hidden_dim] * c.num_layers, c.dropout)
            self.act = nn.ReLU()
            self.head = nn.Linear(c.hidden_dim, STATE_DIM)
        else:
            d = c.transformer_dim
            # Tokens: [v (aligned state-goal-text), 11 keypoints, 3 goal poses, text].
            self.align = nn.Linear(v_dim, d)
            self.keypoint_in = nn.Linear(POSE_DIM, d)
            self.goal_in = nn.Linear(POSE_DIM, d)
            self.text_token = nn.Linear(c.text_dim, d) if c.use_situation else None
            n_tokens = 1 + n_in + (1 if c.use_situation else 0)
            self.token_embed = nn.Parameter(torch.randn(1, n_tokens, d) * 0.02)
            layer = nn.TransformerEncoderLayer(
                d,
                c.num_heads,
                c.transformer_ff_dim,
                c.dropout,
                activation="gelu",
                batch_first=True,
                norm_first=True,
            )
            self.encoder = nn.TransformerEncoder(layer, c.num_layers, enable_nested_tensor=False)
            self.norm = nn.LayerNorm(d)
            self.head = nn.Linear(d, POSE_DIM)
        # Near-zero head: the untrained policy predicts about "hold the current pose" (residual) or the
        # identity, while the backbone still receives gradients from the first step (an exactly zero
        # head would block them and stall the transformer on a plateau).
        nn.init.normal_(self.head.weight, std=1e-3)
        nn.init.zeros_(self.head.bias)

    def pelvis_frame(self, state: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``(p0 (B,1,3), R (B,3,3), L (B,4,4))`` of the current pelvis pose (keypoint 0 of ``state``)."""
        block = frame_block(quat_normalize(state[:, 3:7]), self.frame_basis)
        return state[:, None, :3], block[:, :3, :3], block[:, 3:, 3:]

    def to_local(self, frame: tuple[Tensor, Tensor, Tensor], poses: Tensor) -> Tensor:
        """Poses (B,K,7) relative to ``frame`` (positions m, sign-canonical unit quaternions)."""
        pos, quat = local_from_world(*frame, poses[..., :3], quat_normalize(poses[..., 3:]))
        return torch.cat((pos, quat), -1)

    def _delta(self, x: Tensor, text_embedding: Tensor | None) -> Tensor:
        """The network proper: scaled, masked local poses ``x`` (B, 14, 7) (+ text) -> Δ (B, 11, 7)."""
        b = x.shape[0]
        v = _run_mlp(self.state_goal_mlp, x.view(b, -1), self.training)
        t = None
        if self.text_mlp is not None:
            if text_embedding is None:
                raise HubeInputError(
                    f"this policy uses the situation text: the batch needs {OBS_SITUATION_EMBEDDING!r}"
                )
            t = _run_mlp(self.text_mlp, text_embedding, self.training)
            v = torch.cat((v, t), -1)
        if self.config.backbone == "mlp":
            h = torch.relu(_run_mlp(self.backbone, v, self.training))  # self.act
            return F.linear(h, self.head.weight, self.head.bias).view(b, NUM_KEYPOINTS, POSE_DIM)
        tokens = [
            self.align(v)[:, None],
            self.keypoint_in(x[:, :NUM_KEYPOINTS]),
            self.goal_in(x[:, NUM_KEYPOINTS:]),
        ]
        if self.text_token is not None:
            tokens.append(self.text_token(t)[:, None])
        h = torch.cat(tokens, 1) + self.token_embed
        h = self.norm(self.encoder(h))
        return self.head(h[:, 1 : 1 + NUM_KEYPOINTS])

    def forward(self, state: Tensor, goal: Tensor, text_embedding: Tensor | None):
        # Batch 1 is the robot's closed loop, where every torch op costs microseconds of dispatch:
        # the frame maths runs on whole 7-column pose rows, (x - (p0, 0)) @ diag(R, L), a few ops for
        # all 14 poses (see geometry.frame_block). Same maths as to_local/world_from_local: the
        # quaternions are normalised after the rotation instead of before (|q0⁻¹ ⊗ q| = |q|).
        b = state.shape[0]
        p0 = state[:, :3].unsqueeze(1)  # (B, 1, 3)
        block = frame_block(quat_normalize(state[:, 3:7]), self.frame_basis)  # (B, 7, 7) diag(R, L)
        offset = F.pad(p0, (0, 4))  # (B, 1, 7) = (p0, 0)
        poses = torch.cat((state.reshape(b, NUM_KEYPOINTS, POSE_DIM), goal.reshape(b, len(_EE), POSE_DIM)), 1)
        local_in = normalize_pose_quats(torch.bmm(poses - offset, block), canonical=True)  # (B, 14, 7)
        delta = self._delta(local_in * self.input_weight, text_embedding)
        if self.config.predict_residual:
            # The target's end-effectors are the goal (hindsight: goal = EE(s_{t+k})), so their
            # residuals start from the goal, not from the current pose: reaching the goal is the
            # default and the network spends its capacity on the rest of the body.
            base = torch.addcmul(self.base_hidden, local_in.index_select(1, self.base_index), self.base_visible)
        else:
            base = self.identity_base.expand(b, -1, -1)
        local = normalize_pose_quats(torch.addcmul(base, delta, self.output_scale), canonical=False)
        world = canonical_pose_signs(torch.baddbmm(offset, local, block.mT), self.quat_flip)
        return world, local, (p0, block[:, :3, :3], block[:, 3:, 3:])

    def step_numpy(self, state: np.ndarray, goal: np.ndarray, text_embedding: Tensor | None) -> np.ndarray:
        """``forward(...)[0][0]`` for one sample on the CPU, for the robot's closed loop: state (11, 7)
        or (77,), goal (3, 7) or (21,) numpy -> world poses (11, 7) float64.

        The frame maths (the same formulas as :meth:`forward`) runs in float64 numpy, a few
        microseconds per op instead of a torch dispatch each (at batch 1 those dominated the step);
        the network (:meth:`_delta`) runs in torch on the float32 input, as in :meth:`forward`. The
        result equals :meth:`forward`'s to float32 rounding. Call it under ``torch.inference_mode``.
        """
        k = self._numpy_constants()
        s = np.asarray(state, dtype=np.float64).reshape(NUM_KEYPOINTS, POSE_DIM)
        g = np.asarray(goal, dtype=np.float64).reshape(len(_EE), POSE_DIM)
        q0 = s[0, 3:]
        e = np.empty(5)
        e[:4] = q0 / max(math.sqrt(float(q0 @ q0)), 1e-8)
        e[4] = 1.0
        block = (np.multiply.outer(e, e).reshape(25) @ k["frame_basis"]).reshape(POSE_DIM, POSE_DIM)
        offset = np.zeros(POSE_DIM)
        offset[:3] = s[0, :3]
        local_in = (np.concatenate((s, g)) - offset) @ block  # (14, 7)
        quat = local_in[:, 3:]
        norm = np.maximum(np.sqrt((quat * quat) @ k["ones4"]), 1e-8)
        quat /= np.where(quat[:, 3] < 0, -norm, norm)[:, None]
        x = torch.from_numpy((local_in * k["input_weight"]).astype(np.float32)[None])
        delta = self._delta(x, text_embedding)[0].numpy().astype(np.float64)
        base = local_in[k["base_index"]] * k["base_visible"] + k["base_hidden"] if k["residual"] else k["identity"]
        local = base + delta * k["output_scale"]
        quat = local[:, 3:]
        quat /= np.maximum(np.sqrt((quat * quat) @ k["ones4"]), 1e-8)[:, None]
        world = local @ block.T + offset
        world[world[:, 6] < 0, 3:] *= -1.0
        return world

    def _numpy_constants(self) -> dict[str, Any]:
        """float64 numpy copies of the constant buffers used by :meth:`step_numpy` (built once)."""
        k = self.__dict__.get("_np_constants")
        if k is None:
            k = {
                name: getattr(self, name).detach().cpu().double().numpy().reshape(shape)
                for name, shape in (
                    ("input_weight", (NUM_KEYPOINTS + len(_EE), POSE_DIM)),
                    ("base_visible", (NUM_KEYPOINTS, 1)),
                    ("base_hidden", (NUM_KEYPOINTS, POSE_DIM)),
                    ("identity_base", (NUM_KEYPOINTS, POSE_DIM)),
                    ("output_scale", (POSE_DIM,)),
                )
            }
            k["identity"] = k.pop("identity_base")
            k["base_index"] = self.base_index.cpu().numpy()
            k["frame_basis"] = FRAME_BASIS_64.numpy()
            k["ones4"] = np.ones(4)
            k["residual"] = bool(self.config.predict_residual)
            self.__dict__["_np_constants"] = k
        return k


def hpose_features() -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    """The HPose input/output features (what ``make_policy`` derives from an HPose dataset)."""
    return (
        {
            OBS_STATE: PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
            OBS_GOAL: PolicyFeature(FeatureType.STATE, (GOAL_DIM,)),
        },
        {ACTION: PolicyFeature(FeatureType.ACTION, (STATE_DIM,))},
    )


def _flat_shape_error(name: str, value: Any, dim: int) -> HubeInputError:
    shape = tuple(value.shape) if hasattr(value, "shape") else type(value).__name__
    return HubeInputError(
        f"{name} must be (batch, {dim}) float (poses xyz + quaternion xyzw, see lerobot_hube.skeleton), got {shape}"
    )


class HubePolicy(PreTrainedPolicy):
    """LeRobot policy around :class:`HubeNet` (see the module docstring for the maths).

    ``forward(batch)`` -> ``(loss, metrics)`` for lerobot-train; ``select_action(batch)`` -> ``(B, 77)``
    next poses in the frame of ``observation.state``; :meth:`predict_poses` runs the processors too.
    """

    config_class = HubeConfig
    name = "hube"

    def __init__(
        self, config: HubeConfig, dataset_stats: dict | None = None, dataset_meta: Any | None = None, **kwargs
    ):
        super().__init__(config)
        if not config.input_features and not config.output_features:
            config.input_features, config.output_features = hpose_features()
        config.validate_features()
        self.config = config
        self.model = HubeNet(config)
        self._processors: tuple[Any, Any] | None = None
        self._pretrained_source: str | None = None
        self._dataset_summary = _summarise_dataset(dataset_meta)
        self._run_metrics: dict[str, float] = {}
        self._samples_seen = 0

    # ---- LeRobot API ---------------------------------------------------------------------------

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        """Stateless between steps: nothing to clear."""

    def _inputs(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor, Tensor | None]:
        for key, dim in ((OBS_STATE, STATE_DIM), (OBS_GOAL, GOAL_DIM)):
            if key not in batch:
                raise HubeInputError(
                    f"batch has no {key!r}: HuBE needs observation.state (B,{STATE_DIM}), "
                    f"observation.goal (B,{GOAL_DIM}) and the situation text"
                )
            v = batch[key]
            if not isinstance(v, Tensor) or v.ndim != 2 or v.shape[1] != dim:
                raise _flat_shape_error(key, v, dim)
        state, goal = batch[OBS_STATE], batch[OBS_GOAL]
        if goal.shape[0] != state.shape[0]:
            raise HubeInputError(
                f"observation.goal has batch {goal.shape[0]} but observation.state has {state.shape[0]}"
            )
        for key, v in ((OBS_STATE, state), (OBS_GOAL, goal)):
            if not bool(torch.isfinite(v).all()):
                row = int((~torch.isfinite(v)).any(1).nonzero()[0, 0])
                raise HubeInputError(
                    f"{key} has NaN or inf values (first in batch row {row}): fill or drop those frames"
                )
        text = batch.get(OBS_SITUATION_EMBEDDING)
        if self.config.use_situation:
            if text is None and "task" in batch:
                # A raw batch (no preprocessor): embed the sentences here, with the same shared, cached encoder.
                from .processor_hube import HubeSituationEmbeddingStep

                step = HubeSituationEmbeddingStep(
                    self.config.text_encoder, self.config.text_embedding_dim, self.config.text_max_length
                )
                text = step.embed(batch["task"], state).to(state.dtype)
            if text is None:
                raise HubeInputError(
                    f"batch has neither {OBS_SITUATION_EMBEDDING!r} nor 'task': give the situation sentences in "
                    "batch['task'] (or pass the batch through the policy's preprocessor, which embeds them)"
                )
            if text.ndim != 2 or text.shape != (state.shape[0], self.config.text_embedding_dim):
                raise HubeInputError(
                    f"{OBS_SITUATION_EMBEDDING} must be (batch, {self.config.text_embedding_dim}), got {tuple(text.shape)}"
                )
        return state, goal, text if self.config.use_situation else None

    def forward(self, batch: dict[str, Any], reduction: str = "mean") -> tuple[Tensor, dict]:
        """Training loss: position (m) + rotation (chordal) errors of the predicted s_{t+k}.

        Returns ``(loss, metrics)``; ``reduction="none"`` gives the per-sample loss ``(B,)``.
        Metrics: ``loss_position_m`` / ``mpjpe_m`` (mean keypoint distance, m), ``loss_rotation``
        (chordal), ``mpjoe_rad`` (geodesic angle), ``ee_mpjpe_m`` / ``ee_mpjoe_rad`` (head and hands).
        """
        state, goal, text = self._inputs(batch)
        if ACTION not in batch:
            raise HubeInputError("training batch has no 'action' (the future states s_{t+1..t+H})")
        action = batch[ACTION]
        if action.ndim == 2:
            action = action[:, None]
        if action.ndim != 3 or action.shape[-1] != STATE_DIM or action.shape[0] != state.shape[0]:
            raise HubeInputError(f"action must be (batch, H, {STATE_DIM}), got {tuple(batch[ACTION].shape)}")
        pad = batch.get(f"{ACTION}_is_pad")
        if pad is None:
            pad = torch.zeros(action.shape[:2], dtype=torch.bool, device=action.device)
        weight = (~pad).any(1).float()
        if self.config.hindsight_horizon == 1 or action.shape[1] == 1:
            target = action[:, 0]
        else:
            idx = sample_hindsight_indices(pad)
            target = action[torch.arange(action.shape[0], device=action.device), idx]
            goal = target.reshape(-1, NUM_KEYPOINTS, POSE_DIM)[:, _EE].reshape(-1, GOAL_DIM)
        if not bool(torch.isfinite(target).all()):
            raise HubeInputError("action (target states) has NaN or inf values: fill or drop those frames")
        _, local, frame = self.model(state, goal, text)
        tgt = self.model.to_local(frame, target.reshape(-1, NUM_KEYPOINTS, POSE_DIM))
        pos_err = (local[..., :3] - tgt[..., :3]).pow(2).sum(-1).add(1e-12).sqrt()  # (B, 11) m
        rot_err = chordal_distance(local[..., 3:], tgt[..., 3:])  # (B, 11)
        c = self.config
        per_sample = c.position_loss_weight * pos_err.mean(1) + c.rotation_loss_weight * rot_err.mean(1)
        n = weight.sum().clamp_min(1.0)
        loss = (per_sample * weight).sum() / n
        with torch.no_grad():
            ang = geodesic_angle(local[..., 3:], tgt[..., 3:])
            w = weight[:, None]
            metrics = {
                "loss_rotation": float((rot_err * w).sum() / (n * NUM_KEYPOINTS)),
                "mpjpe_m": float((pos_err * w).sum() / (n * NUM_KEYPOINTS)),
                "mpjoe_rad": float((ang * w).sum() / (n * NUM_KEYPOINTS)),
                "ee_mpjpe_m": float((pos_err[:, _EE] * w).sum() / (n * len(_EE))),
                "ee_mpjoe_rad": float((ang[:, _EE] * w).sum() / (n * len(_EE))),
            }
        if self.training:
            self._track(metrics, float(loss.detach()), state.shape[0])
        if reduction == "none":
            return per_sample * weight, metrics
        return loss, metrics

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Any], **kwargs) -> Tensor:
        """``(B, 1, 77)``: HuBE predicts one pose set per call (no chunking)."""
        return self.select_action(batch)[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Any], **kwargs) -> Tensor:
        """Next poses ``(B, 77)`` (xyz m + unit quaternion xyzw per keypoint) in the frame of the state."""
        state, goal, text = self._inputs(batch)
        world, _, _ = self.model(state, goal, text)
        return world.reshape(state.shape[0], STATE_DIM)

    # ---- Convenience for robot code --------------------------------------------------------------

    def processors(self) -> tuple[Any, Any]:
        """The (preprocessor, postprocessor) pair: the checkpoint's own when loaded from one, else new."""
        if self._processors is None:
            from lerobot.policies.factory import make_pre_post_processors

            pre_post = None
            if self._pretrained_source is not None:
                try:
                    pre_post = make_pre_post_processors(self.config, pretrained_path=self._pretrained_source)
                except (FileNotFoundError, OSError) as exc:
                    logging.warning(
                        "no processors saved with %s (%s): using fresh ones", self._pretrained_source, exc
                    )
            self._processors = pre_post or make_pre_post_processors(self.config)
        return self._processors

    def set_processors(self, preprocessor: Any, postprocessor: Any) -> None:
        self._processors = (preprocessor, postprocessor)

    def predict_poses(
        self, state: Any, goal: Any, tasks: str | list[str] | None = None
    ) -> np.ndarray | Tensor:
        """Poses for a batch of robots/frames, processors included.

        Args:
            state: ``(B, 77)`` or ``(B, 11, 7)`` (or one unbatched state): 11 poses, xyz m + quaternion xyzw.
            goal: ``(B, 21)`` or ``(B, 3, 7)``: head, l_hand, r_hand target poses, same frame.
            tasks: one situation sentence per sample, or one for all (ignored with use_situation=false).
        Returns:
            ``(B, 11, 7)`` next poses with unit sign-canonical quaternions, numpy when ``state`` was numpy.
        """
        as_numpy = not isinstance(state, Tensor)
        st = _as_batch(state, STATE_DIM, "state")
        gl = _as_batch(goal, GOAL_DIM, "goal")
        if gl.shape[0] != st.shape[0]:
            raise HubeInputError(f"goal has batch {gl.shape[0]} but state has {st.shape[0]}")
        batch: dict[str, Any] = {OBS_STATE: st, OBS_GOAL: gl}
        if self.config.use_situation:
            if tasks is None:
                raise HubeInputError("this policy needs a situation sentence per sample (tasks=...)")
            batch["task"] = [tasks] * st.shape[0] if isinstance(tasks, str) else list(tasks)
        elif tasks is not None:
            batch["task"] = [tasks] * st.shape[0] if isinstance(tasks, str) else list(tasks)
        pre, post = self.processors()
        out = post(self.select_action(pre(batch))).reshape(st.shape[0], NUM_KEYPOINTS, POSE_DIM)
        return out.numpy() if as_numpy else out

    # ---- Saving, loading, model card -------------------------------------------------------------

    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None, **kwargs
    ):
        """Load a ``pretrained_model/`` folder or hub repo id saved by lerobot-train or save_pretrained."""
        if config is None:
            load_keys = (
                "force_download",
                "resume_download",
                "proxies",
                "token",
                "cache_dir",
                "local_files_only",
                "revision",
            )
            try:
                config = PreTrainedConfig.from_pretrained(
                    pretrained_name_or_path, **{k: kwargs[k] for k in load_keys if k in kwargs}
                )
            except ValueError as exc:
                if "'hube'" in str(exc) and "not registered" in str(exc):
                    raise ValueError(f"{exc}: {INSTALL_HINT}") from exc
                raise
        if not isinstance(config, HubeConfig):
            raise ValueError(
                f"{pretrained_name_or_path} holds a {getattr(config, 'type', type(config).__name__)!r} policy, "
                "not 'hube': load it with lerobot's make_policy(--policy.path=...) instead"
            )
        policy = super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)
        policy._pretrained_source = str(pretrained_name_or_path)
        return policy

    def push_to_hub(
        self,
        repo_id: str,
        *,
        preprocessor: Any | None = None,
        postprocessor: Any | None = None,
        private: bool | None = None,
        token: str | None = None,
        branch: str | None = None,
        **kwargs,
    ) -> Any:
        """Upload weights, config and model card (README.md), then both processors, to ``repo_id``.

        Goes through LeRobot's own ``HubMixin.push_to_hub`` (three commits, as lerobot-train does). The
        processors default to :meth:`processors` (the checkpoint's own, or new ones from the config).
        """
        if private is None:
            private = self.config.private
        info = super().push_to_hub(repo_id, private=private, token=token, branch=branch, **kwargs)
        if preprocessor is None or postprocessor is None:
            preprocessor, postprocessor = self.processors()
        preprocessor.push_to_hub(repo_id, private=private, token=token, branch=branch)
        postprocessor.push_to_hub(repo_id, private=private, token=token, branch=branch)
        return info

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        super()._save_pretrained(save_directory, state_dict=state_dict)
        # A short card in every checkpoint folder (lerobot-train's hub push replaces it with the full card).
        (Path(save_directory) / "README.md").write_text(self._card_markdown(), encoding="utf-8")

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        card = super().generate_model_card(
            dataset_repo_id,
            model_type,
            license,
            sorted({*(tags or []), "hube", "humanoid", PLUGIN_DISTRIBUTION}),
            cfg=cfg,
            dataset_meta=dataset_meta,
        )
        summary = _summarise_dataset(dataset_meta) or self._dataset_summary
        card.text = self._card_section(dataset_repo_id, summary, cfg) + "\n" + card.text
        return card

    def _track(self, metrics: dict[str, float], loss: float, n: int) -> None:
        """Exponential moving average (factor 0.98) of the training metrics, for the model card."""
        metrics = {"loss": loss, **metrics}
        for k, v in metrics.items():
            old = self._run_metrics.get(k)
            self._run_metrics[k] = v if old is None or not math.isfinite(old) else 0.98 * old + 0.02 * v
        self._samples_seen += n

    def _card_section(self, dataset_repo_id: str | None, summary: dict | None, cfg: Any | None) -> str:
        c = self.config
        lines = [
            "## HuBE policy (lerobot_policy_hube)",
            "",
            "Human-like upper-body behaviour for humanoid robots (HuBE, arXiv 2508.19002): from the current 11",
            "keypoint poses, a goal for head and hands and a situation sentence, the next 11 poses.",
            "",
            f"- Loading needs the plugin: `pip install {PLUGIN_DISTRIBUTION}`, then",
            "  `HubePolicy.from_pretrained(<repo or folder>)` or `lerobot-eval/lerobot-train --policy.path=...`.",
            f"- Dataset: `{dataset_repo_id or (summary or {}).get('repo_id') or 'unknown'}`",
            f"- Backbone: `{c.backbone}` ({sum(p.numel() for p in self.parameters()):,} parameters)",
            f"- Text encoder (frozen, not stored here): `{c.text_encoder}` ({c.text_embedding_dim}-d)"
            if c.use_situation
            else "- Situation text: not used (ablation use_situation=false)",
            f"- Hindsight horizon H: {c.hindsight_horizon}; masked observation groups: {c.masked_observation_groups or 'none'}",
        ]
        if summary:
            lines.append(
                f"- Bodies: {', '.join(summary.get('bodies') or []) or 'not recorded in the dataset'}"
            )
            lines.append(
                f"- Episodes: {summary.get('episodes')}, frames: {summary.get('frames')}, fps: {summary.get('fps')}, "
                f"situations: {summary.get('tasks')}"
            )
        if cfg is not None:
            lines.append(
                f"- Training: {getattr(cfg, 'steps', '?')} steps, batch size {getattr(cfg, 'batch_size', '?')}"
            )
        if self._run_metrics:
            m = self._run_metrics
            lines.append(
                "- Training metrics (moving average at the end of the run): "
                + ", ".join(f"{k} {v:.4g}" for k, v in m.items())
                + f"; samples seen {self._samples_seen:,}"
            )
        return "\n".join(lines) + "\n"

    def _card_markdown(self) -> str:
        from huggingface_hub import ModelCardData

        data = ModelCardData(
            license=self.config.license or "apache-2.0",
            library_name="lerobot",
            pipeline_tag="robotics",
            tags=sorted(
                {"robotics", "lerobot", "hube", "humanoid", PLUGIN_DISTRIBUTION, *(self.config.tags or [])}
            ),
        )
        repo = (self._dataset_summary or {}).get("repo_id")
        return f"---\n{data.to_yaml()}\n---\n\n" + self._card_section(repo, self._dataset_summary, None)


def _as_batch(x: Any, dim: int, name: str) -> Tensor:
    t = torch.as_tensor(np.asarray(x, dtype=np.float32)) if not isinstance(x, Tensor) else x.float()
    if t.ndim == 1:
        t = t[None]
    elif t.ndim == 3 and t.shape[1] * t.shape[2] == dim:
        t = t.reshape(t.shape[0], dim)
    if t.ndim != 2 or t.shape[1] != dim:
        raise _flat_shape_error(name, t, dim)
    return t


def _summarise_dataset(meta: Any | None) -> dict | None:
    """Repo id, bodies, sizes of a LeRobotDatasetMetadata, best effort (for the model card)."""
    if meta is None:
        return None
    summary: dict[str, Any] = {
        "repo_id": getattr(meta, "repo_id", None),
        "episodes": getattr(meta, "total_episodes", None),
        "frames": getattr(meta, "total_frames", None),
        "fps": getattr(meta, "fps", None),
    }
    try:
        summary["tasks"] = len(meta.tasks)
    except Exception:
        summary["tasks"] = None
    bodies: list[str] = []
    try:
        eps = meta.episodes
        cols = [
            c
            for c in getattr(eps, "column_names", [])
            if c.split("/")[-1].split(".")[-1] in ("body", "body_name")
        ]
        for col in cols:
            bodies.extend(str(b) for b in eps[col] if b is not None)
    except Exception:
        pass
    if not bodies:
        # HPose datasets record each episode's body in a sidecar beside LeRobot's metadata
        # (the file format is the contract; policies do not import the dataset room).
        sidecar = Path(str(getattr(meta, "root", ""))) / "meta" / "hpose_episodes.jsonl"
        try:
            for line in sidecar.read_text().splitlines():
                if line.strip():
                    bodies.append(str(json.loads(line).get("body")))
        except (OSError, ValueError):
            pass
    if not bodies and getattr(meta, "robot_type", None):
        bodies = [str(meta.robot_type)]
    summary["bodies"] = sorted(set(bodies))
    return summary
