"""The keyframe grasp-pose detector of GPA (paper III-D, keyframe variant).

The paper uses M2T2, a point-cloud grasp network with custom CUDA operators and weights that
cannot be had here (docs/keyframe.md, GPA for keyframes). This detector works on the same virtual views as the
policies: from an observation and the instruction it predicts the *next grasp*, the keyframe
where the gripper next closes (``data.keyframe.dataset.grasp_pairs``): its TCP position (coarse
and fine heatmaps, decoded as the policy's), its rotation bins, and whether a grasp is pending at
all. The targets come from the demos alone. Its network is the policy's coarse-to-fine pipeline
with ``rvt2`` bodies and :class:`~aloha_gpa.models.keyframe.heads.GraspHeads`; a GPA policy then
freezes its language encoder and fine stage (:meth:`KeyframeGraspDetector.frozen_stage`), which
see the policy's fine views, so their features lie on the policy's token grid, pixel by pixel.

Loss: heatmap CE (both stages) and the three rotation CEs on the samples with a grasp pending,
plus the pending CE on all.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.heads import GraspHeads, noisy_bins
from aloha_gpa.models.keyframe.language import build_language_encoder
from aloha_gpa.models.keyframe.policy import CoarseToFine, FrozenGraspStage
from aloha_gpa.models.keyframe.render import VIEWS, points_to_world
from aloha_gpa.models.keyframe.stages import StageNetwork
from aloha_gpa.rotation_bins import bins_to_quaternion

DETECTOR_FIELDS = (
    "cameras", "resolution", "patch_size", "im_channels", "d_model", "n_heads", "depth",
    "dim_feedforward", "language", "clip_weights", "language_width", "max_tokens", "bounds",
    "rotation_resolution_deg",
)  # fmt: skip
"""The settings a GPA policy and its detector must share (views, pixels, token grid, language)."""


def detector_config(config: KeyframeConfig) -> KeyframeConfig:
    """The detector's configuration that fits a policy's: the same views and sizes, ``rvt2`` bodies."""
    return dataclasses.replace(config, network="rvt2", coarse_only=False, mixer="mamba")


def mismatched_fields(policy: KeyframeConfig, detector: KeyframeConfig) -> dict[str, tuple]:
    """The :data:`DETECTOR_FIELDS` where a policy's and a detector's configurations differ."""
    return {
        name: (getattr(policy, name), getattr(detector, name))
        for name in DETECTOR_FIELDS
        if getattr(policy, name) != getattr(detector, name)
    }


class GraspNetwork(nn.Module):
    """The detector's parts (the names the policy's network uses, for the shared pipeline)."""

    def __init__(self, config: KeyframeConfig) -> None:
        super().__init__()
        self.language = build_language_encoder(
            config.language, config.language_width, config.max_tokens, config.clip_weights
        )
        self.coarse = StageNetwork(config.stage())
        self.fine = StageNetwork(config.stage())
        self.heads = GraspHeads(2 * (2 * config.im_channels) * len(VIEWS), n_bins=config.n_bins)


@dataclass
class GraspPrediction:
    """The next grasp of each sample (world frame) and whether one is pending."""

    position: Tensor  # (B, 3)
    quaternion: Tensor  # (B, 4) wxyz
    pending: Tensor  # (B,) probability


class KeyframeGraspDetector(CoarseToFine):
    """``forward(batch) -> (loss, metrics)`` on ``grasp_pairs`` batches, ``predict(batch)``."""

    def __init__(self, config: KeyframeConfig, *, bf16: bool = False) -> None:
        super().__init__()
        if config.network != "rvt2" or config.coarse_only:
            raise ValueError("detector: expected rvt2 stage bodies and both stages (see detector_config)")
        self.config, self.bf16 = config, bf16
        self.network = GraspNetwork(config)

    def forward(self, batch: dict) -> tuple[Tensor, dict[str, float]]:
        points, position, quaternion = self.augment(batch)
        scene = self.scene(points, batch["colors"], batch["mask"])
        target = (position - scene.centre) * scene.scale
        proprio, descriptions = batch["proprio"].float(), list(batch["description"])
        language = self.network.language(descriptions)
        run = self.training_pass(scene, target, proprio, language, descriptions)
        coarse, fine = self.heatmap_losses(run, target)
        pending = batch["pending"].float()
        count = pending.sum().clamp(min=1)
        bins = self.rotation_bins(quaternion)
        teacher = (
            noisy_bins(bins, self.config.rotation_noise_bins, self.config.n_bins) if self.training else bins
        )
        features = self.sampled_features(run.head_output.features, self.head_location(run, target))
        with self._precision():
            logits = self.network.heads(features, teacher_bins=teacher)
        rotation = F.cross_entropy(logits["rotation"].float().flatten(0, 1), bins.flatten(), reduction="none")
        heatmaps = ((coarse + fine) * pending).sum() / count
        rotation = (rotation.view(-1, 3).sum(dim=1) * pending).sum() / count
        pending_loss = F.cross_entropy(logits["pending"].float(), batch["pending"].long())
        loss = heatmaps + rotation + pending_loss
        terms = {"loss": loss, "heatmaps": heatmaps, "rotation": rotation, "pending": pending_loss}
        return loss, {name: float(value.detach()) for name, value in terms.items()}

    @torch.no_grad()
    def predict(self, batch: dict) -> GraspPrediction:
        scene = self.scene(batch["points"], batch["colors"], batch["mask"])
        proprio, descriptions = batch["proprio"].float(), list(batch["description"])
        language = self.network.language(descriptions)
        run, head_point, cube_point = self.decode_pass(scene, proprio, language, descriptions, None)
        with self._precision():
            logits = self.network.heads(self.sampled_features(run.head_output.features, head_point))
        bins = logits["rotation"].argmax(-1)
        quaternion = bins_to_quaternion(bins.cpu().numpy(), self.config.rotation_resolution_deg)
        return GraspPrediction(
            position=points_to_world(cube_point, scene.centre, scene.scale),
            quaternion=torch.from_numpy(quaternion).float().to(cube_point.device),
            pending=logits["pending"].float().softmax(-1)[:, 1],
        )

    def frozen_stage(self) -> FrozenGraspStage:
        """The language encoder and fine stage a GPA policy fuses in (frozen, eval mode)."""
        return FrozenGraspStage(self.network.language, self.network.fine)


def rotation_error_deg(predicted: Tensor, target: Tensor) -> Tensor:
    """Angles (B,) in degrees between wxyz quaternions (B, 4)."""
    dot = (F.normalize(predicted.double(), dim=-1) * F.normalize(target.double(), dim=-1)).sum(-1).abs()
    return torch.rad2deg(2 * torch.arccos(dot.clamp(max=1.0))).float()


def grasp_errors(prediction: GraspPrediction, batch: dict) -> dict[str, np.ndarray]:
    """Per sample: position error (m) and rotation error (deg) against the target (meaningful
    where ``pending``), whether a grasp is pending, and whether that was predicted right."""
    pending = batch["pending"].bool()
    position = (prediction.position - batch["position"].float()).norm(dim=-1)
    rotation = rotation_error_deg(prediction.quaternion, batch["quaternion"].float())
    return {
        "position_error_m": position.cpu().numpy(),
        "rotation_error_deg": rotation.cpu().numpy(),
        "pending": pending.cpu().numpy(),
        "pending_correct": ((prediction.pending > 0.5) == pending).cpu().numpy(),
    }
