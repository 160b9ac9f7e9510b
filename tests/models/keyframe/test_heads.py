"""Convex upsampling, waypoint feature sampling, bin noise and the autoregressive action heads."""

import torch

from aloha_gpa.models.keyframe.heads import ActionHeads, ConvexUpsample, noisy_bins, sample_features

torch.set_num_threads(1)


def test_convex_upsample_shape():
    up = ConvexUpsample(4, 2, up_ratio=3)
    assert up(torch.randn(2, 4, 5, 6)).shape == (2, 2, 15, 18)


def test_convex_upsample_keeps_a_constant_map_constant():
    torch.manual_seed(0)
    up = ConvexUpsample(4, 1, up_ratio=3)
    with torch.no_grad():
        up.coarse[-1].weight.zero_()
        up.coarse[-1].bias.fill_(2.5)
    torch.testing.assert_close(up(torch.randn(2, 4, 5, 6)), torch.full((2, 1, 15, 18), 2.5))


def test_convex_upsample_with_a_centre_mask_repeats_each_coarse_pixel():
    torch.manual_seed(0)
    r = 3
    up = ConvexUpsample(4, 1, up_ratio=r)
    with torch.no_grad():
        up.mask[-1].weight.zero_()
        up.mask[-1].bias.zero_()
        up.mask[-1].bias[4 * r * r : 5 * r * r] = 1e3  # neighbour 4 of 9 is the centre
    x = torch.randn(2, 4, 5, 6)
    expected = up.coarse(x).repeat_interleave(r, dim=-2).repeat_interleave(r, dim=-1)
    torch.testing.assert_close(up(x), expected)


def test_sample_features_interpolates_on_the_token_grid():
    grid = torch.arange(6.0).view(2, 3)  # token values [[0, 1, 2], [3, 4, 5]]
    channels = torch.stack([grid, -grid])  # (C=2, h=2, w=3)
    maps = torch.stack([channels, 10 * channels])[None]  # (B=1, V=2, 2, 2, 3)
    # patch 4: token (i, j) is centred on pixel 4i + 1.5; pixel (3.5, 5.5) -> token (0.5, 1.0)
    pixels = torch.tensor([[[3.5, 5.5], [-10.0, 100.0]]])  # view 1 clamps to token (0, 2)
    sampled = sample_features(maps, pixels, patch_size=4)
    torch.testing.assert_close(sampled, torch.tensor([[[2.5, -2.5], [20.0, -20.0]]]))
    centre = torch.tensor([[[5.5, 9.5], [1.5, 1.5]]])  # token (1, 2) and token (0, 0) exactly
    torch.testing.assert_close(sample_features(maps, centre, 4), torch.tensor([[[5.0, -5.0], [0.0, 0.0]]]))


def test_noisy_bins_shift_within_range_and_wrap():
    bins = torch.zeros(500, 3, dtype=torch.int64)
    noisy = noisy_bins(bins, 2, 72, torch.Generator().manual_seed(0))
    assert noisy.dtype == torch.int64
    assert set(noisy.unique().tolist()) == {0, 1, 2, 70, 71}
    assert torch.equal(noisy, noisy_bins(bins, 2, 72, torch.Generator().manual_seed(0)))


def _heads_and_features():
    torch.manual_seed(0)
    return ActionHeads(12, hidden=16, n_bins=8).eval(), torch.randn(3, 12)


def test_action_heads_shapes_and_teacher_forcing():
    heads, features = _heads_and_features()
    teacher = torch.tensor([[1, 2, 3], [0, 5, 7], [4, 4, 4]])
    out = heads(features, teacher)
    assert out["rotation"].shape == (3, 3, 8)
    assert out["gripper"].shape == (3, 2) and out["collision"].shape == (3, 2)
    shifted_x = heads(features, teacher + torch.tensor([1, 0, 0]))
    torch.testing.assert_close(shifted_x["rotation"][:, 0], out["rotation"][:, 0])
    assert not torch.allclose(shifted_x["rotation"][:, 1], out["rotation"][:, 1])
    assert not torch.allclose(shifted_x["rotation"][:, 2], out["rotation"][:, 2])
    shifted_y = heads(features, teacher + torch.tensor([0, 1, 0]))
    torch.testing.assert_close(shifted_y["rotation"][:, :2], out["rotation"][:, :2])
    assert not torch.allclose(shifted_y["rotation"][:, 2], out["rotation"][:, 2])
    shifted_z = heads(features, (teacher + torch.tensor([0, 0, 1])) % 8)
    for key in out:
        torch.testing.assert_close(shifted_z[key], out[key])


def test_action_heads_without_teacher_follow_their_own_argmax_chain():
    heads, features = _heads_and_features()
    out = heads(features)
    chain = out["rotation"].argmax(-1)
    chain[:, 2] = 0  # z's bin conditions nothing
    for key, value in heads(features, chain).items():
        torch.testing.assert_close(value, out[key])
