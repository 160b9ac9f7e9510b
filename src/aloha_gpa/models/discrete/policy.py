"""The coarse-to-fine keyframe policy (RVT-2's pipeline), with an ``rvt2`` or ``c2f_ram`` stage body.

One prediction (rvt_discrete.md a.4-a.7):

1. the fused cloud is cropped to the bounds and placed in the unit cube, and rendered into the
   top / front / right views (10 channels);
2. the coarse stage predicts one heatmap per view; the zoom centre is the ground truth plus
   +-5 cm noise in training, the decoded coarse point at test time;
3. the cloud is zoomed x4 around it, re-rendered, and the fine stage predicts fine heatmaps and
   token features;
4. the heads read, per view, the fine features at the keyframe's projection (the true one in
   training, the decoded fine point at test time) and a global max-pool, and predict the rotation
   bins (x -> y -> z, teacher-forced in training), the gripper and the collision flag;
5. the fine point is mapped back to the world.

The loss is RVT-2's: soft-label cross entropy per view and stage, plus the rotation, gripper and
collision cross entropies, all weight 1. In training the batch is SE(3)-augmented first
(``augmentation.se3_augment``: the cloud and the label move together). A batch holds ``points``
(B, N, 3) world metres, ``colors`` (B, N, 3) in [0, 1], ``mask`` (B, N), ``proprio`` (B, 4),
``description`` (B strings) and, to train, ``position`` (B, 3), ``quaternion`` (B, 4) wxyz,
``gripper_open`` (B,) and ``ignore_collisions`` (B,) (see ``data.keyframe_dataset``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from aloha_gpa.models.discrete.augmentation import se3_augment
from aloha_gpa.models.discrete.config import KeyframeConfig
from aloha_gpa.models.discrete.heads import ActionHeads, noisy_bins, sample_features
from aloha_gpa.models.discrete.heatmap import decode, gaussian_heatmaps, heatmap_loss
from aloha_gpa.models.discrete.language import build_language_encoder
from aloha_gpa.models.discrete.render import (
    VIEWS,
    place_in_cube,
    points_to_world,
    project_to_pixels,
    render_views,
    unzoom,
    zoom,
)
from aloha_gpa.models.discrete.stages import StageNetwork, StageOutput
from aloha_gpa.rotation_bins import bins_to_quaternion, quaternion_to_bins

KEYFRAME_POLICY_NAMES = ("rvt2", "c2f_ram")
"""``rvt2``: RVT-2's multi-view transformer per stage; ``c2f_ram``: a RAM module per stage."""


class KeyframeNetwork(nn.Module):
    """The trainable parts: language encoder, coarse and fine stages, action heads."""

    def __init__(self, config: KeyframeConfig) -> None:
        super().__init__()
        self.config = config
        self.language = build_language_encoder(
            config.language, config.language_width, config.max_tokens, config.clip_weights
        )
        self.coarse = StageNetwork(config.stage())
        self.fine = StageNetwork(config.stage())
        feature_dim = 2 * (2 * config.im_channels) * len(VIEWS)  # (global + local) per view
        self.heads = ActionHeads(feature_dim, n_bins=config.n_bins)


@dataclass
class KeyframePrediction:
    """A predicted keyframe (world frame) and what led to it, for logging."""

    position: Tensor  # (B, 3) metres
    quaternion: Tensor  # (B, 4) wxyz
    rotation_bins: Tensor  # (B, 3)
    gripper_open: Tensor  # (B,) 0 / 1
    ignore_collisions: Tensor  # (B,) 0 / 1
    zoom_centre: Tensor  # (B, 3) metres
    coarse_views: Tensor  # (B, V, 10, R, R)
    fine_views: Tensor
    coarse_heatmaps: Tensor  # (B, V, R, R) logits
    fine_heatmaps: Tensor

    def actions(self) -> np.ndarray:
        """RVT's 9-D actions (B, 9): xyz, wxyz, gripper_open, ignore_collisions."""
        flags = torch.stack([self.gripper_open, self.ignore_collisions], dim=-1).to(self.position)
        return torch.cat([self.position, self.quaternion.to(self.position), flags], dim=-1).cpu().numpy()


@dataclass
class _Scene:
    """A batch placed in the cube: points, colours, validity, and the map back to the world."""

    points: Tensor
    colors: Tensor
    mask: Tensor
    centre: Tensor
    scale: Tensor


class KeyframePolicy(nn.Module):
    """``forward(batch) -> (loss, metrics)`` for training, ``predict(batch)`` for the next keyframe."""

    def __init__(self, name: str, config: KeyframeConfig, *, bf16: bool = False) -> None:
        super().__init__()
        if name not in KEYFRAME_POLICY_NAMES:
            raise ValueError(f"policy: unknown name {name!r}; allowed: {list(KEYFRAME_POLICY_NAMES)}")
        if name != config.network:
            raise ValueError(f"policy {name!r}: its config names the {config.network!r} network")
        self.name, self.config, self.bf16 = name, config, bf16
        self.network = KeyframeNetwork(config)

    def reset(self) -> None:
        """Nothing to clear between episodes (the time channel of the proprio carries the step)."""

    def _precision(self) -> torch.autocast:
        device = next(self.parameters()).device.type
        return torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=self.bf16)

    def _scene(self, points: Tensor, colors: Tensor, mask: Tensor) -> _Scene:
        cube, inside, centre, scale = place_in_cube(points.float(), self.config.bounds)
        return _Scene(cube, colors.float(), mask & inside, centre, scale)

    def _render(self, points: Tensor, scene: _Scene) -> Tensor:
        config = self.config
        return render_views(points, scene.colors, scene.mask, config.resolution, config.splat_radius_px)

    def _stage(self, stage: StageNetwork, views: Tensor, proprio: Tensor, language: Tensor) -> StageOutput:
        with self._precision():
            output = stage(views, proprio, language)
        return StageOutput(output.heatmaps.float(), output.features.float())

    def _targets(self, point: Tensor) -> Tensor:
        """Soft labels (B, V, R, R) of cube points (B, 3)."""
        pixels = project_to_pixels(point[:, None], self.config.resolution)[:, 0]
        return gaussian_heatmaps(pixels, self.config.resolution, self.config.heatmap_sigma)

    def _features(self, output: StageOutput, location: Tensor) -> Tensor:
        """(B, 2 C V): per view the global max-pool and the features at ``location``'s projection."""
        pixels = project_to_pixels(location[:, None], self.config.resolution)[:, 0]
        local = sample_features(output.features, pixels, self.config.patch_size)
        pooled = output.features.amax(dim=(-2, -1))
        return torch.cat([pooled, local], dim=-1).flatten(1)

    def _augment(self, batch: dict) -> tuple[Tensor, Tensor, Tensor]:
        points, position, quaternion = (
            batch["points"].float(),
            batch["position"].float(),
            batch["quaternion"].float(),
        )
        if self.training:
            points, position, quaternion = se3_augment(
                points,
                position,
                quaternion,
                bounds=self.config.bounds,
                translation=self.config.augment_translation,
                yaw_deg=self.config.augment_yaw_deg,
            )
        return points, position, quaternion

    def _rotation_bins(self, quaternion: Tensor) -> Tensor:
        bins = quaternion_to_bins(
            quaternion.detach().cpu().double().numpy(), self.config.rotation_resolution_deg
        )
        return torch.from_numpy(bins).to(quaternion.device)

    def forward(self, batch: dict) -> tuple[Tensor, dict[str, float]]:
        """Training loss (heatmap CE per view and stage + rotation, gripper, collision CE) and its terms."""
        points, position, quaternion = self._augment(batch)
        scene = self._scene(points, batch["colors"], batch["mask"].bool())
        target = (position - scene.centre) * scene.scale
        proprio = batch["proprio"].float()
        language = self.network.language(list(batch["description"]))
        coarse = self._stage(self.network.coarse, self._render(scene.points, scene), proprio, language)
        coarse_loss = heatmap_loss(coarse.heatmaps, self._targets(target))
        spread = 2 * self.config.zoom_noise  # a fraction of the cube's size 2
        centre = target
        if self.training:
            centre = target + (torch.rand_like(target) * 2 - 1) * spread
        fine_points = zoom(scene.points, centre, self.config.zoom_factor)
        fine_target = self.config.zoom_factor * (target - centre)
        fine = self._stage(self.network.fine, self._render(fine_points, scene), proprio, language)
        fine_loss = heatmap_loss(fine.heatmaps, self._targets(fine_target))
        bins = self._rotation_bins(quaternion)
        teacher = bins
        if self.training:
            teacher = noisy_bins(bins, self.config.rotation_noise_bins, self.config.n_bins)
        with self._precision():
            logits = self.network.heads(self._features(fine, fine_target), teacher_bins=teacher)
        rotation = F.cross_entropy(logits["rotation"].float().flatten(0, 1), bins.flatten())
        gripper = F.cross_entropy(logits["gripper"].float(), batch["gripper_open"].long())
        collision = F.cross_entropy(logits["collision"].float(), batch["ignore_collisions"].long())
        loss = coarse_loss + fine_loss + 3 * rotation + gripper + collision  # 3 axes, each weight 1
        terms = {
            "loss": loss,
            "coarse_heatmap": coarse_loss,
            "fine_heatmap": fine_loss,
            "rotation": rotation,
            "gripper": gripper,
            "collision": collision,
        }
        return loss, {name: float(value.detach()) for name, value in terms.items()}

    @torch.no_grad()
    def label_heatmaps(self, position: Tensor, zoom_centre: Tensor) -> tuple[Tensor, Tensor]:
        """RVT's soft labels (B, V, R, R) of world positions (B, 3): in the coarse views, and in the
        fine views zoomed around ``zoom_centre`` (B, 3, world), e.g. a prediction's."""
        _, _, centre, scale = place_in_cube(position[:, None].float(), self.config.bounds)
        target = (position.float() - centre) * scale
        fine_centre = (zoom_centre.float() - centre) * scale
        return self._targets(target), self._targets(self.config.zoom_factor * (target - fine_centre))

    @torch.no_grad()
    def predict(self, batch: dict, zoom_centre: Tensor | None = None) -> KeyframePrediction:
        """The next keyframe of each sample of ``batch`` (labels, if any, are ignored).

        ``zoom_centre`` (B, 3, world) replaces the coarse stage's decoded point as the fine stage's
        centre (as training does with the true keyframe), to study the fine stage on its own."""
        scene = self._scene(batch["points"], batch["colors"], batch["mask"].bool())
        proprio = batch["proprio"].float()
        language = self.network.language(list(batch["description"]))
        coarse_views = self._render(scene.points, scene)
        coarse = self._stage(self.network.coarse, coarse_views, proprio, language)
        centre = decode(coarse.heatmaps)
        if zoom_centre is not None:
            centre = (zoom_centre.float() - scene.centre) * scene.scale
        fine_views = self._render(zoom(scene.points, centre, self.config.zoom_factor), scene)
        fine = self._stage(self.network.fine, fine_views, proprio, language)
        fine_point = decode(fine.heatmaps)
        with self._precision():
            logits = self.network.heads(self._features(fine, fine_point))
        bins = torch.stack([logits["rotation"][:, axis].argmax(-1) for axis in range(3)], dim=-1)
        quaternion = bins_to_quaternion(bins.cpu().numpy(), self.config.rotation_resolution_deg)
        cube_point = unzoom(fine_point[:, None], centre, self.config.zoom_factor)[:, 0]
        return KeyframePrediction(
            position=points_to_world(cube_point, scene.centre, scene.scale),
            quaternion=torch.from_numpy(quaternion).float().to(cube_point.device),
            rotation_bins=bins,
            gripper_open=logits["gripper"].argmax(-1),
            ignore_collisions=logits["collision"].argmax(-1),
            zoom_centre=points_to_world(centre, scene.centre, scene.scale),
            coarse_views=coarse_views,
            fine_views=fine_views,
            coarse_heatmaps=coarse.heatmaps,
            fine_heatmaps=fine.heatmaps,
        )
