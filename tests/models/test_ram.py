"""The RAM encoder: per-view attention isolation, shapes, gradients, and use inside ACT."""

import pytest
import torch

from aloha_gpa.models.chunk.act import ACT, act_loss
from aloha_gpa.models.ram import RAMEncoder

from .test_act import batch, tiny_config

torch.set_num_threads(1)


def test_per_view_attention_leaves_other_views_untouched():
    torch.manual_seed(0)
    encoder = RAMEncoder(32, n_views=3, n_layers=1, n_heads=4, dim_feedforward=64, dropout=0.0)
    layer = encoder.layers[0]
    views = torch.randn(2 * 3, 6, 32)  # (B * V, T, d)
    pos = torch.randn(6, 32)
    changed = views.clone()
    changed[1] += torch.randn(6, 32)  # batch 0, view 1
    with torch.no_grad():
        before, after = layer.attend_within_views(views, pos), layer.attend_within_views(changed, pos)
    moved = (before - after).abs().amax(dim=(1, 2))
    assert moved[1] > 0 and torch.all(moved[[0, 2, 3, 4, 5]] == 0)


def test_mamba_stage_mixes_views_and_prefix():
    torch.manual_seed(1)
    encoder = RAMEncoder(32, n_views=2, n_layers=1, n_heads=4, dim_feedforward=64, dropout=0.0)
    tokens, pos = torch.randn(1, 2 + 2 * 4, 32), torch.randn(2 + 2 * 4, 32)
    changed = tokens.clone()
    changed[:, 2 + 4 :] += torch.randn(1, 4, 32)  # only the second view (not a constant: LayerNorm)
    with torch.no_grad():
        before, after = encoder(tokens, pos), encoder(changed, pos)
    assert before.shape == (1, 10, 32)
    assert (before[:, :6] - after[:, :6]).abs().max() > 1e-4  # prefix and first view see it


def test_token_count_must_split_into_views():
    encoder = RAMEncoder(16, n_views=2, n_layers=1, n_heads=2, dim_feedforward=32)
    with pytest.raises(ValueError, match="9 tokens do not split into 2 prefix tokens and 2 equal views"):
        encoder(torch.randn(1, 9, 16), torch.randn(9, 16))
    with pytest.raises(ValueError, match="n_views=0"):
        RAMEncoder(16, n_views=0)


def test_ram_inside_act_trains_every_parameter():
    config = tiny_config(cameras=("top", "left_wrist"))
    encoder = RAMEncoder(config.d_model, n_views=2, n_layers=1, n_heads=4, dim_feedforward=64, d_state=8)
    model = ACT(config, encoder=encoder)
    data = batch(cameras=2, image=(64, 64))
    predicted, posterior = model(data["images"], data["qpos"], data["action"], data["is_pad"])
    assert predicted.shape == (2, 8, 14)
    act_loss(predicted, data["action"], data["is_pad"], posterior, 10.0)[0].backward()
    missing = [name for name, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert missing == []
