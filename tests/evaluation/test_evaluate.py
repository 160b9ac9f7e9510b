"""evaluate(): the scripted oracle reproduces the scripted outcomes, vector envs give the same
records as one env, the policy's observations, videos and step logging."""

import dataclasses

import imageio.v2 as imageio
import numpy as np
import pytest
import torch

from aloha_gpa.data.chunk.generate import rollout_scripted
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.evaluation import EvalConfig, ScriptedOracle, evaluate
from aloha_gpa.models import ACTConfig, Normalizer, PolicyConfig, build_policy

TINY = (60, 80)
SEEDS = [1000, 1001, 1002]


def env(**overrides):
    """transfer_cube without cameras, unless overridden."""
    return EnvConfig("transfer_cube", **{"cameras": (), **overrides})


def config(env_config=None, **overrides):
    settings = {"episodes": 3, "show_progress": False}
    return EvalConfig(env_config or env(), **{**settings, **overrides})


def comparable(record):
    """A record without its wall time."""
    return {k: v for k, v in dataclasses.asdict(record).items() if k != "seconds"}


@pytest.fixture(scope="module")
def current_oracle():
    """Under the "current" profile seeds 1000..1002 end at stages 0, 1 and 4: varied outcomes."""
    return ScriptedOracle(env(physics="current"), SEEDS)


@pytest.fixture(scope="module")
def sequential(current_oracle):
    return evaluate(current_oracle, config(env(physics="current")))


class HoldPolicy:
    """Holds the current joint positions (a torch tensor action) and keeps every observation."""

    def __init__(self, fail_at=None):
        self.observations, self.resets, self.fail_at = [], 0, fail_at

    def reset(self):
        self.resets += 1

    def select_action(self, obs):
        if len(self.observations) == self.fail_at:
            raise RuntimeError("policy failed")
        self.observations.append(obs)
        return obs["qpos"]


class FakeLogger:
    def __init__(self):
        self.calls = []

    def begin_episode(self, name, *, task, control_hz, seed):
        self.calls.append(("begin", name, task, control_hz, seed))

    def log_step(self, step, *, images, qpos, action, stage, success, chunk=None):
        self.calls.append(("step", step, images, qpos, action, stage, success, chunk))

    def end_episode(self, *, success, strict_success, max_stage):
        self.calls.append(("end", success, strict_success, max_stage))


def test_oracle_reaches_exactly_the_scripted_success():
    recorded = env(control_hz=50, physics="act2023")
    rollouts = [rollout_scripted(recorded, seed) for seed in SEEDS[:2]]
    result = evaluate(ScriptedOracle(recorded, SEEDS[:2]), config(episodes=2))
    assert [r.seed for r in result.episodes] == SEEDS[:2]
    assert [(r.max_stage, r.success, r.strict_success) for r in result.episodes] == [
        (r.max_stage, r.success, r.strict_success) for r in rollouts
    ]
    assert all(r.steps == 400 for r in result.episodes)  # no early stop at success
    assert result.summary()["success"]["successes"] == sum(r.success for r in rollouts)


def test_oracle_reproduces_failures_too(current_oracle, sequential):
    expected = [(r.max_stage, r.success, r.strict_success) for r in current_oracle.rollouts]
    assert [(r.max_stage, r.success, r.strict_success) for r in sequential.episodes] == expected
    assert [r.max_stage for r in sequential.episodes] == [0, 1, 4]


def test_vector_envs_give_the_sequential_records(current_oracle, sequential):
    vectorized = evaluate(current_oracle, config(env(physics="current"), num_envs=2))  # 2, then 1
    assert [comparable(r) for r in vectorized.episodes] == [comparable(r) for r in sequential.episodes]
    first, second, third = vectorized.episodes
    assert first.seconds == second.seconds != third.seconds  # one shared batch, then the remainder


def test_an_interrupted_evaluation_resumes_from_its_journal(current_oracle, sequential, tmp_path):
    journal, source = tmp_path / "episodes.jsonl", {"oracle": "transfer_cube"}
    settings = {"journal": journal, "source": source}
    straight = evaluate(current_oracle, config(env(physics="current")), **settings)
    assert [comparable(r) for r in straight.episodes] == [comparable(r) for r in sequential.episodes]
    header, first, _, _ = journal.read_text().splitlines()
    journal.write_text(f"{header}\n{first}\n{first[:10]}")  # killed while writing episode 1
    resumed = evaluate(current_oracle, config(env(physics="current"), num_envs=2), **settings)
    assert resumed.episodes[0] == straight.episodes[0]  # taken from the journal, seconds and all
    assert [comparable(r) for r in resumed.episodes] == [comparable(r) for r in sequential.episodes]
    assert resumed.episodes[1].seconds == resumed.episodes[2].seconds  # 1 and 2 ran as one batch
    assert len(journal.read_text().splitlines()) == 4
    with pytest.raises(ValueError, match="journal of another evaluation"):
        evaluate(current_oracle, config(env(physics="current"), seed=7), **settings)
    with pytest.raises(ValueError, match="journal of another evaluation"):
        evaluate(current_oracle, config(env(physics="current")), journal=journal, source={"oracle": "x"})


def test_a_journal_is_refused_beside_a_recording_and_needs_a_source(tmp_path):
    journal = tmp_path / "episodes.jsonl"
    with pytest.raises(ValueError, match=r"^journal: a recording or videos need every episode"):
        evaluate(HoldPolicy(), config(), logger=FakeLogger(), journal=journal, source={})
    with pytest.raises(ValueError, match=r"^source: a journal needs"):
        evaluate(HoldPolicy(), config(), journal=journal)
    assert not journal.exists()


def test_oracle_rejects_an_unknown_start_state(current_oracle):
    current_oracle.reset()
    with pytest.raises(
        ValueError, match=r"^env_state: .* is the start of no scripted rollout \(seeds \[1000"
    ):
        current_oracle.select_action({"env_state": torch.zeros(1, 7, dtype=torch.float64)})


def test_policy_gets_stacked_tensors_and_video_and_steps_are_written(tmp_path):
    policy, logger = HoldPolicy(), FakeLogger()
    rendered = env(cameras=("top", "left_wrist"), image_size=TINY, render=RenderConfig.fast())
    settings = {"episodes": 1, "seed": 5, "input_size": TINY}
    result = evaluate(policy, config(rendered, **settings), logger=logger, video_dir=tmp_path)
    obs = policy.observations[0]
    assert obs["images"].shape == (1, 2, 3, *TINY) and obs["images"].dtype == torch.uint8
    assert obs["qpos"].shape == (1, 14) and obs["qpos"].dtype == torch.float32
    assert obs["env_state"].shape == (1, 7) and obs["env_state"].dtype == torch.float64
    assert policy.resets == 1 and len(policy.observations) == 400

    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_000.mp4"]
    with imageio.get_reader(tmp_path / "episode_000.mp4") as video:
        assert video.count_frames() == 400 and video.get_meta_data()["fps"] == 50
        frame = video.get_data(0)
    assert frame.shape == (*TINY, 3)
    top = obs["images"][0, 0].permute(1, 2, 0).numpy().astype(float)
    assert np.abs(frame.astype(float) - top).mean() < 8  # the first camera, lossy

    record = result.episodes[0]
    begin, *steps, end = logger.calls
    assert begin == ("begin", "episode_000", "transfer_cube", 50, 5)
    assert [s[1] for s in steps] == list(range(400))
    _, _, images, qpos, action, stage, success, chunk = steps[0]
    assert sorted(images) == ["left_wrist", "top"] and images["top"].shape == (*TINY, 3)
    assert qpos.dtype == np.float64  # the env's own values, not the policy's float32 copy
    np.testing.assert_allclose(qpos, obs["qpos"][0].numpy(), rtol=1e-6)
    assert action.shape == (14,) and (stage, success, chunk) == (0, False, None)
    assert end == ("end", record.success, record.strict_success, record.max_stage)


def test_a_failed_episode_leaves_no_partial_video(tmp_path):
    with pytest.raises(RuntimeError, match="policy failed"):
        evaluate(
            HoldPolicy(fail_at=5),
            config(env(cameras=("top",), image_size=TINY, render=RenderConfig.fast()), episodes=1),
            video_dir=tmp_path,
        )
    assert list(tmp_path.iterdir()) == []


def test_a_torch_policy_runs_in_eval_mode():
    act = ACTConfig(
        state_size=14,
        action_size=14,
        d_model=32,
        n_heads=4,
        dim_feedforward=64,
        chunk_size=8,
        n_encoder_layers=2,
        n_vae_encoder_layers=2,
        latent_dim=8,
    )
    policy = build_policy("act", PolicyConfig(act=act), Normalizer.identity(14, 14)).train()
    rendered = env(cameras=("top",), image_size=(48, 64), render=RenderConfig.fast())
    result = evaluate(policy, config(rendered, episodes=1))
    assert not policy.training and result.episodes[0].steps == 400


class EveryFrame:
    """The same policy without ``needs_frames``: evaluation renders it every frame."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self):
        self.policy.reset()

    def select_action(self, obs):
        return self.policy.select_action(obs)


def tiny_act_policy(**inference):
    from aloha_gpa.models import InferenceConfig

    act = ACTConfig(state_size=14, action_size=14, d_model=32, n_heads=4, dim_feedforward=64,
                    chunk_size=8, n_encoder_layers=1, n_vae_encoder_layers=1, latent_dim=8)  # fmt: skip
    torch.manual_seed(0)
    config = PolicyConfig(act=act, inference=InferenceConfig(**inference))
    return build_policy("act", config, Normalizer.identity(14, 14))


def test_a_queue_policy_gets_only_the_frames_it_reads_and_the_same_records(monkeypatch):
    from aloha_gpa.envs.rendering import CameraRig

    policy = tiny_act_policy()
    renders, render = [], CameraRig.render
    monkeypatch.setattr(CameraRig, "render", lambda rig, data: renders.append(1) or render(rig, data))
    rendered = config(env(cameras=("top",), image_size=(48, 64), render=RenderConfig.fast()), episodes=2)
    skipping = evaluate(policy, rendered)
    # Per episode: the reset's frame and the frame after every 8th step, where a chunk is due.
    assert len(renders) == 2 * (1 + 400 // 8)
    renders.clear()
    every = evaluate(EveryFrame(policy), rendered)
    assert len(renders) == 2 * 401  # each episode's reset and its 400 steps
    assert [comparable(r) for r in skipping.episodes] == [comparable(r) for r in every.episodes]


def test_an_ensembling_policy_reads_every_frame():
    obs = {"images": torch.zeros(1, 1, 3, 48, 64, dtype=torch.uint8), "qpos": torch.zeros(1, 14)}
    queue, ensembling = tiny_act_policy().eval(), tiny_act_policy(temporal_ensemble=0.01).eval()
    for policy in (queue, ensembling):
        policy.reset()
        assert policy.needs_frames()
        policy.select_action(obs)
    assert ensembling.needs_frames() and not queue.needs_frames()


@pytest.mark.parametrize(
    ("overrides", "kwargs", "message"),
    [
        (
            {"num_envs": 2},
            {"logger": FakeLogger()},
            r"^logger: records one episode at a time; use num_envs=1, not 2$",
        ),
        ({}, {"video_dir": "videos"}, r"^video_dir: videos need a camera, but cameras is empty$"),
    ],
)
def test_unsupported_outputs_are_refused(overrides, kwargs, message):
    with pytest.raises(ValueError, match=message):
        evaluate(HoldPolicy(), config(**overrides), **kwargs)


def test_actions_of_the_wrong_shape_are_refused():
    class Short(HoldPolicy):
        def select_action(self, obs):
            return obs["qpos"][:, :13]

    with pytest.raises(
        ValueError, match=r"^select_action: expected actions of shape \(1, 14\), got \(1, 13\)$"
    ):
        evaluate(Short(), config(episodes=1))
