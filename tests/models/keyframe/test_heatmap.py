"""Heatmap labels, their loss, and the factorised 3-D decode against RVT's brute-force one."""

import math

import pytest
import torch

from aloha_gpa.models.keyframe.heatmap import (
    brute_force_scores,
    decode,
    decode_brute_force,
    gaussian_heatmaps,
    grid_scores,
    heatmap_loss,
)
from aloha_gpa.models.keyframe.render import (
    place_in_cube,
    points_to_world,
    project_to_pixels,
    render_views,
    unzoom,
    zoom,
)

torch.set_num_threads(1)


def test_gaussian_heatmaps_sum_to_one_peak_at_the_label_and_vanish_beyond_three_sigma():
    pixels = torch.tensor([[[5.0, 7.0], [10.3, 2.6], [0.2, 15.4]]])
    heat = gaussian_heatmaps(pixels, 16, sigma=1.5)
    assert heat.shape == (1, 3, 16, 16)
    torch.testing.assert_close(heat.sum(dim=(-2, -1)), torch.ones(1, 3))
    rows, cols = torch.meshgrid(torch.arange(16.0), torch.arange(16.0), indexing="ij")
    for v in range(3):
        peak = int(heat[0, v].argmax())
        assert (peak // 16, peak % 16) == tuple(pixels[0, v].round().long().tolist())
        distance = ((rows - pixels[0, v, 0]) ** 2 + (cols - pixels[0, v, 1]) ** 2).sqrt()
        assert (heat[0, v][distance > 4.5 + 1e-4] == 0).all()
        assert (heat[0, v][distance < 4.5 - 1e-4] > 0).all()
    unnormalised = torch.exp(-((rows - 5) ** 2 + (cols - 7) ** 2) / (2 * 1.5**2))
    ratio = heat[0, 0] / unnormalised
    torch.testing.assert_close(ratio[heat[0, 0] > 0], ratio[5, 7].expand(int((heat[0, 0] > 0).sum())))


def test_heatmap_loss_is_soft_target_cross_entropy_per_view_averaged():
    torch.manual_seed(0)
    logits = torch.randn(2, 3, 8, 8)
    targets = gaussian_heatmaps(torch.rand(2, 3, 2) * 7, 8)
    expected = -(targets.flatten(2) * logits.flatten(2).log_softmax(-1)).sum(-1).mean()
    torch.testing.assert_close(heatmap_loss(logits, targets), expected)
    assert heatmap_loss(targets.clamp_min(1e-30).log(), targets) < heatmap_loss(logits, targets)


def peaked_logits(batch: int, resolution: int) -> torch.Tensor:
    """Logits of Gaussian heatmaps at the projections of random cube points, plus a little noise."""
    pixels = project_to_pixels(torch.rand(batch, 1, 3) * 1.8 - 0.9, resolution)[:, 0]
    return 5 * gaussian_heatmaps(pixels, resolution) * resolution + 0.01 * torch.randn(
        batch, 3, resolution, resolution
    )


@pytest.mark.parametrize("resolution", [8, 12, 16])
@pytest.mark.parametrize("kind", ["random", "peaked"])
def test_the_factorised_decode_equals_the_brute_force_decode(resolution, kind):
    torch.manual_seed(resolution)
    logits = (
        torch.randn(4, 3, resolution, resolution) * 3 if kind == "random" else peaked_logits(4, resolution)
    )
    reference, _ = brute_force_scores(logits)
    torch.testing.assert_close(grid_scores(logits).flatten(1), reference, atol=1e-6, rtol=1e-5)
    fast, slow = decode(logits), decode_brute_force(logits)
    same = (fast == slow).all(-1)
    best = reference.max(-1).values
    # Equal argmax, or (float ties only) a point of the same best score.
    assert same.all() or torch.allclose(reference.gather(1, grid_index(fast, resolution)), best, atol=1e-6)


def grid_index(points: torch.Tensor, resolution: int) -> torch.Tensor:
    """Flat grid index (B, 1) of pixel-centre cube points (B, 3), x slowest."""
    i, j, k = ((points + 1) * resolution / 2).floor().long().unbind(-1)
    return ((i * resolution + j) * resolution + k)[:, None]


def heatmap_decode(points: torch.Tensor, resolution: int) -> torch.Tensor:
    """Label heatmaps at the points' (B, 3) projections, used as logits, decoded back to (B, 3)."""
    pixels = project_to_pixels(points[:, None], resolution)[:, 0]
    return decode(gaussian_heatmaps(pixels, resolution).clamp_min(1e-30).log())


@pytest.mark.parametrize("resolution", [32, 224])
def test_point_to_render_to_heatmap_to_decode_recovers_the_point_in_both_stages(resolution):
    torch.manual_seed(4)
    batch = 3
    world_target = torch.tensor([0.2, 0.0, 1.1]) + (torch.rand(batch, 3) - 0.5) * 0.8
    cloud = torch.cat([world_target[:, None], torch.rand(batch, 200, 3) + torch.tensor([-0.3, -0.5, 0.6])], 1)
    cube, mask, centre, scale = place_in_cube(cloud)
    image = render_views(cube, torch.rand(batch, 201, 3), mask, resolution)
    target = cube[:, 0]
    pixels = project_to_pixels(target[:, None], resolution)[:, 0].round().long()
    for b in range(batch):
        for v in range(3):
            assert image[b, v, 6, pixels[b, v, 0], pixels[b, v, 1]] != -1  # the target's splat is drawn

    coarse = heatmap_decode(target, resolution)
    assert ((coarse - target).norm(dim=-1) < 2 / resolution).all()

    zoom_centre = target + (torch.rand(batch, 3) * 2 - 1) * 0.1  # within 5 cm in the 1 m scene
    zoomed_cloud = zoom(cube, zoom_centre)
    render_views(zoomed_cloud, torch.rand(batch, 201, 3), mask, resolution)  # the fine stage renders too
    fine = unzoom(heatmap_decode(zoomed_cloud[:, 0], resolution)[:, None], zoom_centre)[:, 0]
    assert ((fine - target).norm(dim=-1) < 2 / resolution / 4).all()
    world_error = (points_to_world(fine, centre, scale) - world_target).norm(dim=-1)
    assert (world_error < 2 / resolution / 4 / float(scale) + 1e-6).all()
    assert math.isclose(float(scale), 2.0)
