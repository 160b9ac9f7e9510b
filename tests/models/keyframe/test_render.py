"""The virtual-view renderer: geometry, z-buffer, splats, channels, and the cube/zoom transforms."""

import math

import pytest
import torch

from aloha_gpa.geometry import SCENE_BOUNDS
from aloha_gpa.models.keyframe.render import (
    VIEWS,
    place_in_cube,
    points_to_world,
    project_to_pixels,
    render_views,
    unzoom,
    zoom,
)

torch.set_num_threads(1)

# The documented orientation: per view (column, row, depth) as functions of the cube point.
EXPLICIT = {
    "top": lambda x, y, z: (x, -y, 1 - z),
    "front": lambda x, y, z: (y, -z, 1 - x),
    "right": lambda x, y, z: (-x, -z, 0.5 - y),
}


def render_one(point, resolution=32, rgb=(0.2, 0.4, 0.6)):
    points = torch.tensor([[point]])
    features = torch.tensor([[rgb]])
    return render_views(points, features, torch.ones(1, 1, dtype=torch.bool), resolution)


def test_views_are_rvt2_three_views_and_the_projection_matches_the_documented_orientation():
    assert [view.name for view in VIEWS] == ["top", "front", "right"]
    torch.manual_seed(0)
    points = torch.rand(2, 50, 3) * 2 - 1
    pixels = project_to_pixels(points, 16)
    for v, view in enumerate(VIEWS):
        col, row, _ = EXPLICIT[view.name](*points.unbind(-1))
        torch.testing.assert_close(pixels[:, :, v, 0], (row + 1) * 8 - 0.5)
        torch.testing.assert_close(pixels[:, :, v, 1], (col + 1) * 8 - 0.5)


def test_a_known_point_renders_at_its_projected_pixel_with_a_two_pixel_splat():
    resolution, point = 32, (0.31, -0.52, 0.17)
    image = render_one(point, resolution)[0]
    pixels = project_to_pixels(torch.tensor([[point]]), resolution)[0, 0].round().long()
    for v in range(3):
        row, col = pixels[v].tolist()
        torch.testing.assert_close(image[v, :3, row, col], torch.tensor(point) / 0.52)
        torch.testing.assert_close(image[v, 3:6, row, col], torch.tensor([0.2, 0.4, 0.6]))
        covered = image[v, 6] != -1
        expected = torch.zeros(resolution, resolution, dtype=torch.bool)
        expected[row - 2 : row + 3, col - 2 : col + 3] = True
        assert torch.equal(covered, expected)
        assert torch.equal(image[v, 3, covered], torch.full((25,), 0.2))


def test_the_point_nearest_each_eye_wins_a_shared_pixel():
    # Two points on one line along each view axis share a pixel; the nearer wins, in either order.
    # The right view's far point sits behind its eye (y = 0.7 > 0.5 is still nearer: no near plane).
    cases = {
        "top": ((0.1, 0.1, 0.5), (0.1, 0.1, -0.5)),
        "front": ((0.5, 0.1, 0.1), (-0.5, 0.1, 0.1)),
        "right": ((0.1, 0.7, 0.1), (0.1, -0.4, 0.1)),
    }
    red, green = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    for v, view in enumerate(VIEWS):
        near, far = cases[view.name]
        for points, features in (([near, far], [red, green]), ([far, near], [green, red])):
            points = torch.tensor([points])
            image = render_views(points, torch.tensor([features]), torch.ones(1, 2, dtype=torch.bool), 16)
            row, col = project_to_pixels(points, 16)[0, 0, v].round().long().tolist()
            assert torch.equal(image[0, v, 3:6, row, col], torch.tensor(red))


def test_empty_pixels_location_channels_and_mean_subtracted_depth():
    torch.manual_seed(1)
    points = torch.rand(2, 40, 3) * 1.6 - 0.8
    image = render_views(points, torch.rand(2, 40, 3), torch.ones(2, 40, dtype=torch.bool), 24)
    assert image.shape == (2, 3, 10, 24, 24)
    depth = image[:, :, 6]
    empty = depth == -1
    assert empty.any() and (~empty).any()
    assert torch.equal(image[:, :, :6].masked_select(empty[:, :, None]), torch.zeros(int(empty.sum()) * 6))
    for b in range(2):
        for v in range(3):
            assert abs(float(depth[b, v][~empty[b, v]].mean())) < 1e-5
    line = torch.linspace(-1, 1, 24)
    assert torch.equal(image[:, :, 7], torch.linspace(-1, 1, 3)[None, :, None, None].expand(2, 3, 24, 24))
    assert torch.equal(image[:, :, 8], line[:, None].expand(2, 3, 24, 24))
    assert torch.equal(image[:, :, 9], line[None, :].expand(2, 3, 24, 24))


def reference_render(points, features, mask, resolution, radius=2):
    """A slow per-point, per-pixel z-buffer in pure Python, from the documented view formulas."""
    batch, count = len(points), len(points[0])
    out = torch.zeros(batch, 3, 10, resolution, resolution)
    for b in range(batch):
        valid = [n for n in range(count) if mask[b][n]]
        peak = max(abs(c) for n in valid for c in points[b][n])
        for v, view in enumerate(VIEWS):
            best = {}
            for n in valid:
                col, row, depth = EXPLICIT[view.name](*points[b][n])
                r0, c0 = math.floor((row + 1) * resolution / 2), math.floor((col + 1) * resolution / 2)
                for r in range(r0 - radius, r0 + radius + 1):
                    for c in range(c0 - radius, c0 + radius + 1):
                        inside = 0 <= r < resolution and 0 <= c < resolution
                        if inside and ((r, c) not in best or depth < best[(r, c)][0]):
                            best[(r, c)] = (depth, n)
            out[b, v, 6] = -1
            mean = sum(d for d, _ in best.values()) / len(best)
            for (r, c), (depth, n) in best.items():
                values = [x / peak for x in points[b][n]] + list(features[b][n]) + [depth - mean]
                out[b, v, :7, r, c] = torch.tensor(values)
            out[b, v, 7] = torch.linspace(-1, 1, 3)[v]
            out[b, v, 8] = torch.linspace(-1, 1, resolution)[:, None]
            out[b, v, 9] = torch.linspace(-1, 1, resolution)[None, :]
    return out


def test_the_batched_render_equals_a_slow_reference_loop():
    torch.manual_seed(2)
    points = (torch.rand(2, 30, 3) * 2 - 1).double()
    features = torch.rand(2, 30, 3).double()
    mask = torch.rand(2, 30) > 0.2
    image = render_views(points, features, mask, 16)
    expected = reference_render(points.tolist(), features.tolist(), mask.tolist(), 16)
    torch.testing.assert_close(image.float(), expected, atol=1e-5, rtol=0)


def test_nan_and_out_of_bounds_points_are_dropped():
    world = torch.tensor([[[0.2, 0.0, 1.1], [float("nan"), 0.0, 1.1], [0.8, 0.0, 1.1], [0.2, 0.0, 0.5]]])
    cube, mask, centre, scale = place_in_cube(world)
    assert mask.tolist() == [[True, False, False, False]]
    assert torch.isfinite(cube).all()
    torch.testing.assert_close(centre, torch.tensor([0.2, 0.0, 1.1]))
    torch.testing.assert_close(scale, torch.tensor(2.0))
    image = render_views(cube, torch.ones(1, 4, 3), mask, 16)
    alone = render_views(cube[:, :1], torch.ones(1, 1, 3), mask[:, :1], 16)
    assert torch.equal(image, alone)


@pytest.mark.parametrize("bounds", [SCENE_BOUNDS, (-1.0, -0.5, 0.0, 1.0, 0.5, 0.8)])
def test_place_in_cube_and_zoom_round_trip(bounds):
    torch.manual_seed(3)
    low, high = torch.tensor(bounds[:3]), torch.tensor(bounds[3:])
    world = low + torch.rand(2, 64, 3) * (high - low)
    cube, mask, centre, scale = place_in_cube(world, bounds)
    assert mask.all() and cube.abs().max() <= 1 + 1e-6
    assert float(cube.abs().amax(dim=(0, 1)).max()) > 0.9  # the largest extent fills [-1, 1]
    torch.testing.assert_close(points_to_world(cube, centre, scale), world)
    zoom_centre = torch.rand(2, 3) * 0.2 - 0.1
    zoomed = zoom(cube, zoom_centre)
    torch.testing.assert_close(zoomed, 4 * (cube - zoom_centre[:, None]))
    torch.testing.assert_close(unzoom(zoomed, zoom_centre), cube)
