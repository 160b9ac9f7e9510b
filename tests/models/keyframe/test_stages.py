"""Both stage networks: shapes, gradients to every parameter, config checks, rvt2's per-view half."""

import pytest
import torch

from aloha_gpa.models.keyframe.stages import LEAKY_SLOPE, PreNormLayer, StageConfig, StageNetwork

torch.set_num_threads(1)

TINY = dict(
    resolution=16,
    patch_size=4,
    im_channels=8,
    d_model=16,
    n_heads=2,
    depth=2,
    dim_feedforward=32,
    language_width=12,
    d_state=4,
)


def _inputs(batch: int = 2, tokens: int = 5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    torch.manual_seed(0)
    return torch.randn(batch, 3, 10, 16, 16), torch.randn(batch, 4), torch.randn(batch, tokens, 12)


CONFIGS = [
    StageConfig("rvt2", **TINY),
    StageConfig("c2f_ram", **TINY),
    StageConfig("c2f_ram", **{**TINY, "d_model": 32, "mixer": "mamba2"}),  # expand 2 * 32 = one 64-head
]


@pytest.mark.parametrize("config", CONFIGS, ids=["rvt2", "c2f_ram-mamba", "c2f_ram-mamba2"])
def test_stage_shapes_and_gradients_to_every_parameter(config):
    torch.manual_seed(0)
    network = StageNetwork(config)
    out = network(*_inputs())
    assert out.heatmaps.shape == (2, 3, 16, 16)
    assert out.features.shape == (2, 3, 16, 4, 4)
    (out.heatmaps.sum() + out.features.sum()).backward()
    bad = [
        name
        for name, parameter in network.named_parameters()
        if parameter.requires_grad and (parameter.grad is None or not torch.isfinite(parameter.grad).all())
    ]
    assert not bad


def test_networks_differ_only_in_the_body():
    shared = [
        {name: p.shape for name, p in StageNetwork(config).named_parameters() if not name.startswith("body.")}
        for config in CONFIGS[:2]
    ]
    assert shared[0] == shared[1]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"network": "vit"}, "network"),
        ({"resolution": 18}, "resolution"),
        ({"depth": 0}, "depth"),
        ({"depth": 3}, "depth"),
        ({"network": "c2f_ram", "mixer": "lstm"}, "mixer"),
    ],
)
def test_config_validation(change, field):
    with pytest.raises(ValueError, match=rf"^StageConfig\.{field}:"):
        StageConfig(**{"network": "rvt2", **TINY, **change})


def test_c2f_ram_accepts_an_odd_depth():
    assert StageConfig("c2f_ram", **{**TINY, "depth": 3}).depth == 3


def test_rvt2_first_half_attends_within_each_view_only():
    network = StageNetwork(StageConfig("rvt2", **{**TINY, "depth": 4, "dropout": 0.0})).eval()
    captured = []
    network.body.view_layers[-1].register_forward_hook(lambda module, args, output: captured.append(output))
    images, proprio, language = _inputs()
    changed = images.clone()
    changed[:, 0] += torch.randn_like(changed[:, 0])
    with torch.no_grad():
        first, second = network(images, proprio, language), network(changed, proprio, language)
    before, after = (output.view(2, 3, 16, -1) for output in captured)  # (B*V, T, d) -> (B, V, T, d)
    assert not torch.allclose(before[:, 0], after[:, 0])
    torch.testing.assert_close(before[:, 1:], after[:, 1:])
    # the joint half then mixes the views
    assert not torch.allclose(first.heatmaps[:, 1], second.heatmaps[:, 1])


def test_rvt2_layer_is_rvts_attention_then_geglu():
    """RVT's layer: x + attn(LN(x)), then + W2 (a * GELU(g)) of LN; dropout only on the attention
    probabilities (with that dropout off, training mode computes exactly what eval does)."""
    torch.manual_seed(0)
    layer = PreNormLayer(16, 2, 24, dropout=0.1)
    x = torch.randn(3, 5, 16)
    layer.eval()
    with torch.no_grad():
        normed = layer.attention_norm(x)
        attended = x + layer.attention(*(normed.transpose(0, 1),) * 3, need_weights=False)[0].transpose(0, 1)
        value, gate = layer.ffn.project_in(layer.ffn_norm(attended)).chunk(2, dim=-1)
        expected = attended + layer.ffn.project_out(value * torch.nn.functional.gelu(gate))
        torch.testing.assert_close(layer(x), expected)
        layer.train()
        assert not torch.equal(layer(x), expected)  # the attention's dropout is on in training
        layer.attention.dropout = 0.0
        torch.testing.assert_close(layer(x), expected, rtol=0, atol=0)  # and there is no other
    assert layer.ffn.project_in.out_features == 2 * 24 and layer.ffn.project_out.in_features == 24


def test_token_projections_are_rvts_dense_blocks():
    """The language projection is RVT's DenseBlock: Linear (zero bias) -> GroupNorm(4) over each
    token's channels -> LeakyReLU(0.02); a token's output depends on that token alone."""
    block = StageNetwork(StageConfig("rvt2", **TINY)).language_in
    linear, norm, activation = block
    assert norm.num_groups == 4 and activation.negative_slope == LEAKY_SLOPE == 0.02 and not linear.bias.any()
    x = _inputs()[2]
    with torch.no_grad():
        out = block(x)
        flat = torch.nn.functional.group_norm(linear(x).reshape(-1, 16), 4, norm.weight, norm.bias)
        torch.testing.assert_close(out, activation(flat).view_as(out))
        changed = x.clone()
        changed[0, 1] += 1.0
        torch.testing.assert_close(block(changed)[:, 2:], out[:, 2:])  # the other tokens are unchanged
