"""GPA: the grasp-pose detector, its loss, the frozen trunk, PLoFusion, and GPA inside ACT/RAM."""

import pytest
import torch

from aloha_gpa.models.chunk.act import ACT, act_loss
from aloha_gpa.models.chunk.gpa import FrozenGraspTrunk, GraspAugmentation, GraspPoseDetector, grasp_loss
from aloha_gpa.models.fusion import PLoFusion
from aloha_gpa.models.ram import RAMEncoder

from .test_act import batch, tiny_config

torch.set_num_threads(1)


def test_detector_outputs_per_arm_pose_and_validity():
    detector = GraspPoseDetector(n_cameras=2)
    pose, logit = detector(torch.randint(0, 256, (3, 2, 3, 64, 64), dtype=torch.uint8))
    assert pose.shape == (3, 2, 9) and logit.shape == (3, 2)
    one_arm = GraspPoseDetector(n_arms=1, hidden=32)
    pose, logit = one_arm(torch.randint(0, 256, (3, 1, 3, 64, 64), dtype=torch.uint8))
    assert one_arm.n_arms == 1 and pose.shape == (3, 1, 9) and logit.shape == (3, 1)


def test_grasp_loss_ignores_the_pose_of_invalid_arms():
    pose, logit = torch.randn(4, 2, 9), torch.randn(4, 2)
    target, valid = torch.randn(4, 2, 9), torch.tensor([[True, False]] * 4)
    loss, metrics = grasp_loss(pose, logit, target, valid)
    changed = target.clone()
    changed[:, 1] += 10.0
    loss_changed, _ = grasp_loss(pose, logit, changed, valid)
    torch.testing.assert_close(loss, loss_changed)
    distance = (pose[:, 0, :3] - target[:, 0, :3]).norm(dim=-1).mean()
    assert metrics["position_error_m"] == pytest.approx(float(distance), rel=1e-5)


def test_pretraining_reduces_the_loss():
    torch.manual_seed(0)
    detector = GraspPoseDetector(hidden=64)
    images = torch.randint(0, 256, (4, 1, 3, 32, 32), dtype=torch.uint8)
    target = torch.randn(4, 2, 9) * 0.1
    valid = torch.tensor([[True, True], [True, False], [False, True], [True, True]])
    optimizer = torch.optim.AdamW(detector.parameters(), lr=1e-3)
    losses = []
    for _ in range(150):
        loss, _ = grasp_loss(*detector(images), target, valid)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 5, (losses[0], losses[-1])


def test_frozen_trunk_has_no_gradients_and_stays_in_eval_mode():
    trunk = FrozenGraspTrunk(GraspPoseDetector())
    trunk.train()
    assert not trunk.training and not any(m.training for m in trunk.modules())
    assert not any(p.requires_grad for p in trunk.parameters())
    features = trunk(torch.rand(2, 2, 3, 64, 96))
    assert features.shape == (2, 2 * 2 * 3, 512) and not features.requires_grad


def test_plofusion_checks_the_grid():
    fusion = PLoFusion(32, n_heads=4, dim_feedforward=64)
    memory, pos = torch.randn(2, 2 + 6, 32), torch.randn(8, 32)
    assert fusion(memory, pos, torch.randn(2, 6, 512)).shape == (2, 8, 32)
    with pytest.raises(ValueError, match="5 grasp locations for 6 image tokens"):
        fusion(memory, pos, torch.randn(2, 5, 512))


@pytest.mark.parametrize("use_ram", [False, True], ids=["gpa_act", "gpa_ram"])
def test_gpa_policy_trains_everything_but_the_frozen_trunk(use_ram):
    config = tiny_config()
    trunk = FrozenGraspTrunk(GraspPoseDetector())
    fusion = GraspAugmentation(trunk, PLoFusion(config.d_model, n_heads=4, dim_feedforward=64))
    encoder = (
        RAMEncoder(32, n_views=1, n_layers=1, n_heads=4, dim_feedforward=64, d_state=8) if use_ram else None
    )
    model = ACT(config, encoder=encoder, fusion=fusion)
    model.train()
    frozen_before = {k: v.clone() for k, v in trunk.state_dict().items()}
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    data = batch(image=(64, 64))
    predicted, posterior = model(data["images"], data["qpos"], data["action"], data["is_pad"])
    act_loss(predicted, data["action"], data["is_pad"], posterior, 10.0)[0].backward()
    missing = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert missing == []
    assert all(p.grad is None for p in trunk.parameters())
    optimizer.step()
    assert all(torch.equal(frozen_before[k], v) for k, v in trunk.state_dict().items())
    assert not trunk.training
