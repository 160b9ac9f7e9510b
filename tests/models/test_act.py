"""ACT: configuration checks, shapes, gradients, the masked loss, and overfitting one batch."""

import pytest
import torch

from aloha_gpa.models.chunk.act import ACT, ACTConfig, act_loss

torch.set_num_threads(1)


def tiny_config(**overrides) -> ACTConfig:
    settings = {
        "state_size": 14,  # ALOHA's qpos and joint action widths
        "action_size": 14,
        "d_model": 32,
        "n_heads": 4,
        "dim_feedforward": 64,
        "chunk_size": 8,
        "n_encoder_layers": 2,
        "n_vae_encoder_layers": 2,
        "latent_dim": 8,
    }
    return ACTConfig(**{**settings, **overrides})


def batch(size=2, chunk=8, image=(64, 64), cameras=1, seed=0):
    generator = torch.Generator().manual_seed(seed)
    is_pad = torch.zeros(size, chunk, dtype=torch.bool)
    is_pad[-1, chunk - 3 :] = True
    return {
        "images": torch.randint(0, 256, (size, cameras, 3, *image), dtype=torch.uint8, generator=generator),
        "qpos": torch.randn(size, 14, generator=generator),
        "action": torch.randn(size, chunk, 14, generator=generator),
        "is_pad": is_pad,
    }


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"chunk_size": 0}, r"expected positive values, got \{'chunk_size': 0\}"),
        ({"state_size": 0}, r"expected positive values, got \{'state_size': 0\}"),
        (
            {"d_model": 30, "n_heads": 4},
            r"d_model must divide by n_heads and by 4, got d_model=30, n_heads=4",
        ),
        ({"dropout": 1.0}, r"dropout must lie in \[0, 1\), got 1.0"),
        ({"cameras": ()}, "cameras must name at least one camera"),
    ],
)
def test_config_errors_name_the_values(overrides, message):
    with pytest.raises(ValueError, match=message):
        tiny_config(**overrides)


def test_sizes_are_required():
    with pytest.raises(TypeError, match="state_size"):
        ACTConfig()
    with pytest.raises(TypeError, match="action_size"):
        ACTConfig(state_size=14)


def test_defaults_are_acts_sim_setting():
    config = ACTConfig(14, 14)
    assert (config.state_size, config.action_size) == (14, 14)
    values = (config.d_model, config.n_heads, config.dim_feedforward, config.n_encoder_layers)
    assert values == (512, 8, 3200, 4)
    assert (config.n_decoder_layers, config.chunk_size, config.latent_dim, config.kl_weight) == (
        1,
        100,
        32,
        10.0,
    )
    assert len(ACT(tiny_config(n_decoder_layers=7)).decoder_layers) == 7


def test_shapes_in_training_and_inference():
    model = ACT(tiny_config(cameras=("top", "angle")))
    data = batch(cameras=2)
    predicted, (mu, logvar) = model(data["images"], data["qpos"], data["action"], data["is_pad"])
    assert predicted.shape == (2, 8, 14) and mu.shape == logvar.shape == (2, 8)
    model.eval()
    with torch.no_grad():
        first, posterior = model(data["images"], data["qpos"])
        second, _ = model(data["images"], data["qpos"])
    assert posterior is None and torch.equal(first, second)  # z = 0: deterministic


def test_state_and_action_sizes_come_from_the_config():
    model = ACT(tiny_config(state_size=7, action_size=16))
    data = batch()
    qpos, action = data["qpos"][:, :7], torch.randn(2, 8, 16)
    predicted, (mu, _) = model(data["images"], qpos, action, data["is_pad"])
    assert predicted.shape == (2, 8, 16) and mu.shape == (2, 8)


def test_every_trainable_parameter_gets_a_gradient():
    model = ACT(tiny_config())
    data = batch()
    predicted, posterior = model(data["images"], data["qpos"], data["action"], data["is_pad"])
    loss, _ = act_loss(predicted, data["action"], data["is_pad"], posterior, 10.0)
    loss.backward()
    missing = [name for name, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert missing == []


def test_padded_entries_do_not_change_the_loss_or_the_latent():
    torch.manual_seed(0)
    model = ACT(tiny_config()).eval()  # eval: no dropout; the latent is still encoded from actions
    data = batch()
    changed = data["action"].clone()
    changed[data["is_pad"]] += 100.0
    with torch.no_grad():
        mu, logvar = model.encode_latent(data["qpos"], data["action"], data["is_pad"])
        mu2, logvar2 = model.encode_latent(data["qpos"], changed, data["is_pad"])
    torch.testing.assert_close((mu, logvar), (mu2, logvar2))
    predicted = torch.randn(2, 8, 14)
    loss, _ = act_loss(predicted, data["action"], data["is_pad"], None, 10.0)
    loss_changed, _ = act_loss(predicted, changed, data["is_pad"], None, 10.0)
    torch.testing.assert_close(loss, loss_changed)
    valid = ~data["is_pad"]
    expected = (predicted - data["action"]).abs()[valid].mean()
    torch.testing.assert_close(loss, expected)


def test_overfits_one_tiny_batch():
    torch.manual_seed(0)
    model = ACT(tiny_config(dropout=0.0))
    data = batch(image=(32, 32))
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(300):
        predicted, posterior = model(data["images"], data["qpos"], data["action"], data["is_pad"])
        loss, _ = act_loss(predicted, data["action"], data["is_pad"], posterior, 10.0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])


def test_encoder_is_pluggable():
    class Recording(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.seen = None

        def forward(self, tokens, pos):
            self.seen = (tokens.shape, pos.shape)
            return tokens

    encoder = Recording()
    model = ACT(tiny_config(), encoder=encoder).eval()
    data = batch(image=(64, 96))
    model(data["images"], data["qpos"])
    assert encoder.seen == ((2, 2 + 2 * 3, 32), (2 + 2 * 3, 32))
