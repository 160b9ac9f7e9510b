"""Grasp-Pretraining Augmentation (paper III-D, ALOHA variant).

``GraspPoseDetector``: a ResNet18 trunk and a small head that predict, per arm (left, right),
the gripper pose at the arm's next grasp (position 3 + 6-D rotation) and a validity logit. It is
pretrained on ``data.GraspDataset`` with :func:`grasp_loss`. Then the head is dropped and the
trunk frozen (:class:`FrozenGraspTrunk`: no gradients, BatchNorm always in eval mode).

``PLoFusion``: the frozen trunk's feature map lies on the same grid as the policy's image tokens
(same cameras, same stride 32), so the two are concatenated per location, projected to d, and
passed through self-attention together with the latent and proprio tokens; the result is the
decoder's memory.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from aloha_gpa.geometry import POSE_SIZE
from aloha_gpa.models.backbones import TRUNK_CHANNELS, ImageNormalize, ResNetTrunk
from aloha_gpa.models.fusion import PLoFusion


class GraspPoseDetector(nn.Module):
    """Images (B, V, 3, H, W) -> pose (B, arms, 9) and validity logits (B, arms).

    ``n_arms`` is the data's arm count (ALOHA: 2, left then right).
    """

    def __init__(
        self, n_cameras: int = 1, *, n_arms: int = 2, hidden: int = 256, frozen_batchnorm: bool = False
    ) -> None:
        super().__init__()
        self.n_cameras, self.n_arms = n_cameras, n_arms
        self.normalize = ImageNormalize()
        self.trunk = ResNetTrunk(frozen_batchnorm=frozen_batchnorm)
        self.head = nn.Sequential(
            nn.Linear(n_cameras * TRUNK_CHANNELS, hidden),
            nn.ReLU(),
            nn.Linear(hidden, n_arms * (POSE_SIZE + 1)),
        )

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        batch = images.shape[0]
        features = self.trunk(self.normalize(images.flatten(0, 1)))  # (B*V, 512, h, w)
        pooled = rearrange(features.mean(dim=(2, 3)), "(b v) c -> b (v c)", b=batch)
        out = rearrange(self.head(pooled), "b (a k) -> b a k", a=self.n_arms)
        return out[..., :POSE_SIZE], out[..., POSE_SIZE]


def grasp_loss(
    pose: torch.Tensor, valid_logit: torch.Tensor, target_pose: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, dict[str, float]]:
    """Validity BCE + L1 on position and 6-D rotation of the arms with a valid label.

    Metrics: ``position_error_m`` (mean distance) and ``rotation_error`` (mean L1 of the 6-D
    rotation) over valid labels, and the validity accuracy.
    """
    valid_f = valid.float()
    bce = F.binary_cross_entropy_with_logits(valid_logit, valid_f)
    count = valid_f.sum().clamp(min=1)
    position = (pose[..., :3] - target_pose[..., :3]).abs().sum(-1)
    rotation = (pose[..., 3:] - target_pose[..., 3:]).abs().sum(-1)
    regression = ((position + rotation) * valid_f).sum() / count
    loss = bce + regression
    with torch.no_grad():
        distance = (pose[..., :3] - target_pose[..., :3]).norm(dim=-1)
    metrics = {
        "loss": float(loss.detach()),
        "position_error_m": float((distance * valid_f).sum() / count),
        "rotation_error": float((rotation.detach() * valid_f).sum() / count / 6),
        "validity_accuracy": float(((valid_logit.detach() > 0) == valid).float().mean()),
    }
    return loss, metrics


class FrozenGraspTrunk(nn.Module):
    """The pretrained detector's trunk without its head: frozen, BatchNorm always in eval mode.

    ``forward(images (B, V, 3, H, W))`` returns grid features (B, V * h * w, 512), view-major and
    row-major like the policy's image tokens.
    """

    def __init__(self, detector: GraspPoseDetector) -> None:
        super().__init__()
        self.normalize = ImageNormalize()
        self.trunk = detector.trunk
        for parameter in self.trunk.parameters():
            parameter.requires_grad_(False)
        self.train(False)

    def train(self, mode: bool = True) -> FrozenGraspTrunk:
        """Always eval: the frozen BatchNorm statistics never update."""
        return super().train(False)

    @torch.no_grad()
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        batch = images.shape[0]
        features = self.trunk(self.normalize(images.flatten(0, 1)))
        return rearrange(features, "(b v) c h w -> b (v h w) c", b=batch)


class GraspAugmentation(nn.Module):
    """GPA inside a policy: the frozen grasp trunk plus PLoFusion.

    ``forward(memory, pos, images)`` returns the fused memory for ACT's decoder.
    """

    def __init__(self, trunk: FrozenGraspTrunk, fusion: PLoFusion) -> None:
        super().__init__()
        self.trunk, self.fusion = trunk, fusion

    def forward(self, memory: torch.Tensor, pos: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
        return self.fusion(memory, pos, self.trunk(images))
