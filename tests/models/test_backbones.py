"""The image tokenizer: token grid, shared trunk, frozen BatchNorm, local weights, positions."""

import pytest
import torch
import torchvision
from einops import rearrange
from safetensors.torch import save_file

from aloha_gpa.models.backbones import ImageTokenizer, ResNetTrunk, sine_position_embedding

torch.set_num_threads(1)


def test_480x640_gives_15x20_tokens_per_camera():
    tokenizer = ImageTokenizer(64).eval()
    images = torch.randint(0, 256, (1, 2, 3, 480, 640), dtype=torch.uint8)
    with torch.no_grad():
        tokens, pos = tokenizer(images)
    assert tokens.shape == (1, 600, 64) and pos.shape == (600, 64)
    torch.testing.assert_close(pos[:300], pos[300:])  # the same grid for every camera


def test_cameras_share_the_trunk_and_keep_their_order():
    tokenizer = ImageTokenizer(32).eval()
    images = torch.rand(2, 2, 3, 64, 96)
    with torch.no_grad():
        tokens, _ = tokenizer(images)
        swapped, _ = tokenizer(images.flip(1))
        first_alone, _ = tokenizer(images[:, :1])
    per_camera = 2 * 3
    torch.testing.assert_close(tokens[:, :per_camera], swapped[:, per_camera:])
    torch.testing.assert_close(tokens[:, :per_camera], first_alone, atol=1e-5, rtol=1e-5)
    white_uint8 = torch.full((1, 3, 2, 2), 255, dtype=torch.uint8)
    torch.testing.assert_close(tokenizer.normalize(white_uint8), tokenizer.normalize(torch.ones(1, 3, 2, 2)))


def test_frozen_batchnorm_has_no_trainable_statistics():
    trunk = ResNetTrunk(frozen_batchnorm=True)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in trunk.modules())
    trainable = sum(p.numel() for p in trunk.parameters())
    plain = sum(p.numel() for p in ResNetTrunk().parameters())
    assert trainable < plain  # BatchNorm affine parameters became buffers
    before = {k: v.clone() for k, v in trunk.state_dict().items()}
    trunk.train()
    trunk(torch.rand(2, 3, 64, 64))
    assert all(torch.equal(before[k], v) for k, v in trunk.state_dict().items())


@pytest.mark.parametrize("suffix", [".safetensors", ".pth"])
def test_local_weights_file_is_loaded(tmp_path, suffix):
    source = torchvision.models.resnet18(weights=None)
    state = {k: v.contiguous() for k, v in source.state_dict().items()}
    path = tmp_path / f"resnet18{suffix}"
    save_file(state, path) if suffix == ".safetensors" else torch.save(state, path)
    trunk = ResNetTrunk(weights=path)
    torch.testing.assert_close(trunk.body[0].weight, source.conv1.weight)
    torch.testing.assert_close(trunk.body[7][1].conv2.weight, source.layer4[1].conv2.weight)


def test_bad_weights_files_are_reported(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing\.pth: backbone weights file not found"):
        ResNetTrunk(weights=tmp_path / "missing.pth")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"junk\.pth: not a readable weights file"):
        ResNetTrunk(weights=junk)
    partial = tmp_path / "partial.safetensors"
    save_file({"conv1.weight": torch.zeros(64, 3, 7, 7)}, partial)
    with pytest.raises(ValueError, match=r"partial\.safetensors: not a ResNet18 state dict \(missing"):
        ResNetTrunk(weights=partial)


def test_sine_position_embedding():
    grid = sine_position_embedding(15, 20, 64)
    assert grid.shape == (64, 15, 20) and grid.abs().max() <= 1.0
    flat = grid.flatten(1).T  # (300, 64): every position distinct
    assert torch.cdist(flat, flat).add(torch.eye(300) * 10).min() > 1e-3
    torch.testing.assert_close(grid[:32, 3, 0], grid[:32, 3, 19])  # y half depends on the row only
    with pytest.raises(ValueError, match="multiple of 4"):
        sine_position_embedding(2, 2, 30)


def test_bad_image_shape():
    with pytest.raises(
        ValueError, match=r"images: expected \(batch, n_cameras, 3, H, W\), got \(1, 3, 32, 32\)"
    ):
        ImageTokenizer(16)(torch.rand(1, 3, 32, 32))


def test_position_rows_cached_under_inference_mode_serve_training_too():
    tokenizer = ImageTokenizer(16)
    images = torch.rand(1, 1, 3, 64, 64)
    with torch.inference_mode():
        tokenizer.eval()(images)
    tokenizer.train()
    tokens, pos = tokenizer(images)
    (tokens + pos).sum().backward()  # an inference tensor here would refuse autograd
    torch.testing.assert_close(pos, rearrange(sine_position_embedding(2, 2, 16), "d h w -> (h w) d"))
