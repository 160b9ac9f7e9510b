"""The coarse-to-fine keyframe policy (RVT-2's pipeline), with an ``rvt2`` or ``c2f_ram`` stage body.

One prediction (RVT-2's ``rvt/mvt/mvt.py`` and ``mvt_single.py``; docs/keyframe.md):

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

Variants, one class: ``c_ram`` is the paper's coarse-only ablation (no zoom, no fine stage: the
heads read the coarse features); ``gpa_rvt2`` / ``gpa_c2f_ram`` add Grasp-Pretraining
Augmentation: a frozen grasp detector's fine stage (``models.keyframe.grasp``) sees the same
fine views, and PLoFusion concatenates its token features with the policy's, pixel by pixel,
and applies self-attention; the fine translation heatmap is upsampled from the fused features
and the heads read them (the paper's F_GPA feeds all four heads).

The loss is RVT-2's: soft-label cross entropy per view and stage, plus the rotation, gripper and
collision cross entropies, all weight 1. In training the batch is SE(3)-augmented first
(``augmentation.se3_augment``: the cloud and the label move together). A batch holds ``points``
(B, N, 3) world metres, ``colors`` (B, N, 3) in [0, 1], ``mask`` (B, N), ``proprio`` (B, 4),
``description`` (B strings) and, to train, ``position`` (B, 3), ``quaternion`` (B, 4) wxyz,
``gripper_open`` (B,) and ``ignore_collisions`` (B,) (see ``data.keyframe.dataset``).
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from torch import Tensor, nn

from aloha_gpa.models.bf16_weights import Bf16Weights
from aloha_gpa.models.fusion import PLoFusion
from aloha_gpa.models.keyframe.augmentation import se3_augment
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.heads import ActionHeads, noisy_bins, sample_features
from aloha_gpa.models.keyframe.heatmap import decode, heatmap_loss, soft_labels
from aloha_gpa.models.keyframe.language import build_language_encoder
from aloha_gpa.models.keyframe.render import (
    VIEWS,
    place_in_cube,
    points_to_world,
    project_to_pixels,
    render_views,
    unzoom,
    zoom,
)
from aloha_gpa.models.keyframe.stages import StageNetwork, StageOutput
from aloha_gpa.rotation_bins import bins_to_quaternion, quaternion_to_bins

POLICY_BODIES = {
    "rvt2": "rvt2",
    "c2f_ram": "c2f_ram",
    "c_ram": "c2f_ram",
    "gpa_rvt2": "rvt2",
    "gpa_c2f_ram": "c2f_ram",
}
"""Each keyframe policy's stage body (``KeyframeConfig.network``)."""
KEYFRAME_POLICY_NAMES = tuple(POLICY_BODIES)
"""``rvt2``: RVT-2's multi-view transformer per stage; ``c2f_ram``: a RAM module per stage;
``c_ram``: the coarse stage alone; ``gpa_*``: with a frozen grasp detector fused in."""


def is_gpa(name: str) -> bool:
    return name.startswith("gpa_")


def keyframe_config(policy: str, **values: Any) -> KeyframeConfig:
    """The :class:`KeyframeConfig` of keyframe policy ``policy`` (its stage body; ``c_ram``:
    coarse only) with ``values`` for the other fields."""
    if policy not in POLICY_BODIES:
        raise ValueError(f"policy: unknown keyframe policy {policy!r}; allowed: {list(POLICY_BODIES)}")
    return KeyframeConfig(network=POLICY_BODIES[policy], coarse_only=policy == "c_ram", **values)


class FrozenGraspStage(nn.Module):
    """A pretrained grasp detector's language encoder and fine stage, frozen (no gradient, eval mode).

    ``forward(views, proprio, descriptions) -> (B, V, C, h, w)``: its token features of the given
    fine-stage views, on the same grid as the policy's.
    """

    def __init__(self, language: nn.Module, stage: StageNetwork) -> None:
        super().__init__()
        self.language, self.stage = language, stage
        for parameter in self.parameters():
            parameter.requires_grad_(False)
        self.train(False)

    def train(self, mode: bool = True) -> FrozenGraspStage:
        """Always eval: dropout off, whatever the policy's mode."""
        return super().train(False)

    @torch.no_grad()
    def forward(self, views: Tensor, proprio: Tensor, descriptions: list[str]) -> Tensor:
        return self.stage.encode(views, proprio, self.language(descriptions))


class KeyframeNetwork(nn.Module):
    """The parts of a keyframe policy: language encoder, coarse and fine stages, action heads, and
    for GPA the frozen grasp stage with its PLoFusion."""

    def __init__(self, config: KeyframeConfig, grasp: FrozenGraspStage | None = None) -> None:
        super().__init__()
        self.language = build_language_encoder(
            config.language, config.language_width, config.max_tokens, config.clip_weights
        )
        self.coarse = StageNetwork(config.stage())
        self.fine = None if config.coarse_only else StageNetwork(config.stage())
        channels = 2 * config.im_channels
        self.heads = ActionHeads(2 * channels * len(VIEWS), n_bins=config.n_bins)  # (global + local) per view
        self.grasp = grasp
        self.fusion = self.fusion_pos = None
        if grasp is not None:
            grasp_channels = 2 * grasp.stage.config.im_channels
            self.fusion = PLoFusion(
                channels,
                n_prefix=0,
                n_layers=config.fusion_layers,
                n_heads=config.fusion_heads,
                dim_feedforward=2 * channels,
                dropout=config.dropout,
                grasp_channels=grasp_channels,
            )
            tokens = len(VIEWS) * (config.resolution // config.patch_size) ** 2
            self.fusion_pos = nn.Parameter(torch.randn(tokens, channels) * 0.02)


@dataclass
class KeyframePrediction:
    """A predicted keyframe (world frame) and what led to it, for logging."""

    position: Tensor  # (B, 3) metres
    quaternion: Tensor  # (B, 4) wxyz
    rotation_bins: Tensor  # (B, 3)
    gripper_open: Tensor  # (B,) 0 / 1
    ignore_collisions: Tensor  # (B,) 0 / 1
    zoom_centre: Tensor  # (B, 3) metres (coarse-only: the coarse point)
    coarse_views: Tensor  # (B, V, 10, R, R)
    fine_views: Tensor  # coarse-only: the coarse views
    coarse_heatmaps: Tensor  # (B, V, R, R) logits
    fine_heatmaps: Tensor  # coarse-only: the coarse heatmaps

    def actions(self) -> np.ndarray:
        """RVT's 9-D actions (B, 9): xyz, wxyz, gripper_open, ignore_collisions."""
        flags = torch.stack([self.gripper_open, self.ignore_collisions], dim=-1).to(self.position)
        return torch.cat([self.position, self.quaternion.to(self.position), flags], dim=-1).cpu().numpy()


@dataclass
class Scene:
    """A batch placed in the cube: points, colours, validity, and the map back to the world."""

    points: Tensor
    colors: Tensor
    mask: Tensor
    centre: Tensor
    scale: Tensor


@dataclass
class _Pass:
    """One forward pass of both stages: what the losses and the heads need."""

    coarse: StageOutput
    coarse_views: Tensor
    head_output: StageOutput  # the fine stage's (coarse-only: the coarse stage's)
    head_views: Tensor
    centre: Tensor  # the zoom centre, cube frame (coarse-only: zeros in training, the coarse point)


class CoarseToFine(nn.Module):
    """What the keyframe policy and the grasp detector share: cube placement, rendering, the stages
    under bf16, soft labels, zooming and the features the heads read (``self.network`` holds
    ``language``, ``coarse``, ``fine``)."""

    config: KeyframeConfig
    bf16: bool
    network: nn.Module

    def _precision(self) -> AbstractContextManager:
        """bf16 autocast when configured (with cached bf16 weights at inference: ``Bf16Weights``)."""
        if getattr(self, "_bf16_weights", None) is None:
            self._bf16_weights = Bf16Weights(self)
        return self._bf16_weights.autocast(next(self.parameters()).device.type, self.bf16)

    def scene(self, points: Tensor, colors: Tensor, mask: Tensor) -> Scene:
        cube, inside, centre, scale = place_in_cube(points.float(), self.config.bounds)
        return Scene(cube, colors.float(), mask.bool() & inside, centre, scale)

    def render(self, points: Tensor, scene: Scene) -> Tensor:
        config = self.config
        return render_views(points, scene.colors, scene.mask, config.resolution, config.splat_radius_px)

    def run_stage(self, stage: StageNetwork, views: Tensor, proprio: Tensor, language: Tensor) -> StageOutput:
        with self._precision():
            output = stage(views, proprio, language)
        return StageOutput(output.heatmaps.float(), output.features.float())

    def fine_output(
        self, views: Tensor, proprio: Tensor, language: Tensor, descriptions: list[str]
    ) -> StageOutput:
        """The fine stage's heatmaps and features of the zoomed ``views`` (GPA fuses here)."""
        return self.run_stage(self.network.fine, views, proprio, language)

    def targets(self, point: Tensor) -> Tensor:
        """Soft labels (B, V, R, R) of cube points (B, 3)."""
        return soft_labels(point, self.config.resolution, self.config.heatmap_sigma)

    def sampled_features(self, maps: Tensor, location: Tensor) -> Tensor:
        """(B, 2 C V): per view the global max-pool of ``maps`` (B, V, C, h, w) and its features
        at ``location``'s (B, 3, cube frame of the maps' views) projection."""
        pixels = project_to_pixels(location[:, None], self.config.resolution)[:, 0]
        local = sample_features(maps, pixels, self.config.patch_size)
        return torch.cat([maps.amax(dim=(-2, -1)), local], dim=-1).flatten(1)

    def augment(self, batch: dict) -> tuple[Tensor, Tensor, Tensor]:
        """The batch's cloud, target position and rotation, SE(3)-augmented in training."""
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

    def rotation_bins(self, quaternion: Tensor) -> Tensor:
        bins = quaternion_to_bins(
            quaternion.detach().cpu().double().numpy(), self.config.rotation_resolution_deg
        )
        return torch.from_numpy(bins).to(quaternion.device)

    def training_pass(
        self, scene: Scene, target: Tensor, proprio: Tensor, language: Tensor, descriptions: list[str]
    ) -> _Pass:
        """Both stages, zoomed at the target (plus noise in training); see the module docstring."""
        views = self.render(scene.points, scene)
        coarse = self.run_stage(self.network.coarse, views, proprio, language)
        if self.network.fine is None:
            return _Pass(coarse, views, coarse, views, torch.zeros_like(target))
        centre = target
        if self.training:
            spread = 2 * self.config.zoom_noise  # a fraction of the cube's size 2
            centre = target + (torch.rand_like(target) * 2 - 1) * spread
        fine_views = self.render(zoom(scene.points, centre, self.config.zoom_factor), scene)
        fine = self.fine_output(fine_views, proprio, language, descriptions)
        return _Pass(coarse, views, fine, fine_views, centre)

    def heatmap_losses(self, run: _Pass, target: Tensor) -> tuple[Tensor, Tensor]:
        """Per-sample soft-label CE of the coarse and the fine stage (B,), averaged over views."""
        coarse = heatmap_loss(run.coarse.heatmaps, self.targets(target), reduction="none")
        if self.network.fine is None:
            return coarse, torch.zeros_like(coarse)
        fine_target = self.config.zoom_factor * (target - run.centre)
        return coarse, heatmap_loss(run.head_output.heatmaps, self.targets(fine_target), reduction="none")

    def head_location(self, run: _Pass, target: Tensor) -> Tensor:
        """The target in the head stage's frame (cube, or zoomed around the centre)."""
        return target if self.network.fine is None else self.config.zoom_factor * (target - run.centre)

    def decode_pass(
        self,
        scene: Scene,
        proprio: Tensor,
        language: Tensor,
        descriptions: list[str],
        zoom_centre: Tensor | None,
    ) -> tuple:
        """Test time: (pass, head-frame point, cube point) with the decoded points."""
        views = self.render(scene.points, scene)
        coarse = self.run_stage(self.network.coarse, views, proprio, language)
        point = decode(coarse.heatmaps)
        if self.network.fine is None:
            return _Pass(coarse, views, coarse, views, point), point, point
        centre = point if zoom_centre is None else (zoom_centre.float() - scene.centre) * scene.scale
        fine_views = self.render(zoom(scene.points, centre, self.config.zoom_factor), scene)
        fine = self.fine_output(fine_views, proprio, language, descriptions)
        fine_point = decode(fine.heatmaps)
        cube_point = unzoom(fine_point[:, None], centre, self.config.zoom_factor)[:, 0]
        return _Pass(coarse, views, fine, fine_views, centre), fine_point, cube_point

    @torch.no_grad()
    def label_heatmaps(self, position: Tensor, zoom_centre: Tensor) -> tuple[Tensor, Tensor]:
        """RVT's soft labels (B, V, R, R) of world positions (B, 3): in the coarse views, and in the
        fine views zoomed around ``zoom_centre`` (B, 3, world), e.g. a prediction's."""
        _, _, centre, scale = place_in_cube(position[:, None].float(), self.config.bounds)
        target = (position.float() - centre) * scale
        if self.config.coarse_only:
            return self.targets(target), self.targets(target)
        fine_centre = (zoom_centre.float() - centre) * scale
        return self.targets(target), self.targets(self.config.zoom_factor * (target - fine_centre))


class KeyframePolicy(CoarseToFine):
    """``forward(batch) -> (loss, metrics)`` for training, ``predict(batch)`` for the next keyframe."""

    def __init__(
        self, name: str, config: KeyframeConfig, *, bf16: bool = False, grasp: FrozenGraspStage | None = None
    ) -> None:
        super().__init__()
        if name not in KEYFRAME_POLICY_NAMES:
            raise ValueError(f"policy: unknown name {name!r}; allowed: {list(KEYFRAME_POLICY_NAMES)}")
        if POLICY_BODIES[name] != config.network or config.coarse_only != (name == "c_ram"):
            raise ValueError(
                f"policy {name!r}: its config names the {config.network!r} network"
                f"{' (coarse only)' if config.coarse_only else ''}"
            )
        if is_gpa(name) != (grasp is not None):
            raise ValueError(f"policy {name!r}: {'needs' if is_gpa(name) else 'takes no'} a grasp detector")
        self.name, self.config, self.bf16 = name, config, bf16
        self.network = KeyframeNetwork(config, grasp)

    def reset(self) -> None:
        """Nothing to clear between episodes (the time channel of the proprio carries the step)."""

    def fine_output(
        self, views: Tensor, proprio: Tensor, language: Tensor, descriptions: list[str]
    ) -> StageOutput:
        """The fine stage's output; for GPA its features fused with the frozen grasp stage's by
        PLoFusion, and the translation heatmap upsampled from the fused features (the paper's
        Q_F = Upsample[MLP_trans(F_GPA)]), so that the grasp features reach every head."""
        network = self.network
        if network.fusion is None:
            return super().fine_output(views, proprio, language, descriptions)
        grasp = rearrange(network.grasp(views, proprio, descriptions), "b v c h w -> b (v h w) c")
        with self._precision():
            maps = network.fine.encode(views, proprio, language)
            tokens = rearrange(maps, "b v c h w -> b (v h w) c")
            fused = network.fusion(tokens, network.fusion_pos, grasp)
            fused = rearrange(fused, "b (v h w) c -> b v c h w", v=maps.shape[1], h=maps.shape[-2])
            heatmaps = network.fine.upsample(fused)
        return StageOutput(heatmaps.float(), fused.float())

    def forward(self, batch: dict) -> tuple[Tensor, dict[str, float]]:
        """Training loss (RVT's: the heatmap CE averaged over every view of both stages, plus the
        three rotation CEs, gripper and collision CE, each weight 1) and its terms."""
        points, position, quaternion = self.augment(batch)
        scene = self.scene(points, batch["colors"], batch["mask"])
        target = (position - scene.centre) * scene.scale
        proprio, descriptions = batch["proprio"].float(), list(batch["description"])
        language = self.network.language(descriptions)
        run = self.training_pass(scene, target, proprio, language, descriptions)
        coarse_loss, fine_loss = (loss.mean() for loss in self.heatmap_losses(run, target))
        bins = self.rotation_bins(quaternion)
        teacher = (
            noisy_bins(bins, self.config.rotation_noise_bins, self.config.n_bins) if self.training else bins
        )
        features = self.sampled_features(run.head_output.features, self.head_location(run, target))
        with self._precision():
            logits = self.network.heads(features, teacher_bins=teacher)
        rotation = F.cross_entropy(logits["rotation"].float().flatten(0, 1), bins.flatten())
        gripper = F.cross_entropy(logits["gripper"].float(), batch["gripper_open"].long())
        collision = F.cross_entropy(logits["collision"].float(), batch["ignore_collisions"].long())
        # RVT's trans_loss is one mean over every view of both stages: half of each stage's mean
        heatmap = coarse_loss if self.network.fine is None else (coarse_loss + fine_loss) / 2
        loss = heatmap + 3 * rotation + gripper + collision  # 3 axes, each weight 1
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
    def predict(self, batch: dict, zoom_centre: Tensor | None = None) -> KeyframePrediction:
        """The next keyframe of each sample of ``batch`` (labels, if any, are ignored).

        ``zoom_centre`` (B, 3, world) replaces the coarse stage's decoded point as the fine stage's
        centre (as training does with the true keyframe), to study the fine stage on its own."""
        scene = self.scene(batch["points"], batch["colors"], batch["mask"])
        proprio, descriptions = batch["proprio"].float(), list(batch["description"])
        language = self.network.language(descriptions)
        run, head_point, cube_point = self.decode_pass(scene, proprio, language, descriptions, zoom_centre)
        features = self.sampled_features(run.head_output.features, head_point)
        with self._precision():
            logits = self.network.heads(features)
        bins = torch.stack([logits["rotation"][:, axis].argmax(-1) for axis in range(3)], dim=-1)
        quaternion = bins_to_quaternion(bins.cpu().numpy(), self.config.rotation_resolution_deg)
        return KeyframePrediction(
            position=points_to_world(cube_point, scene.centre, scene.scale),
            quaternion=torch.from_numpy(quaternion).float().to(cube_point.device),
            rotation_bins=bins,
            gripper_open=logits["gripper"].argmax(-1),
            ignore_collisions=logits["collision"].argmax(-1),
            zoom_centre=points_to_world(run.centre, scene.centre, scene.scale),
            coarse_views=run.coarse_views,
            fine_views=run.head_views,
            coarse_heatmaps=run.coarse.heatmaps,
            fine_heatmaps=run.head_output.heatmaps,
        )
