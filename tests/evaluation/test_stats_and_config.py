"""The Wilson interval, the interval of a rate difference, and EvalConfig's checks."""

import dataclasses
import math

import pytest

from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.evaluation import EvalConfig, difference_interval, ordering, wilson_interval


def wilson_by_formula(k, n, z=1.96):
    """Wilson's interval written out: (p + z²/2n ± z·sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)."""
    p = k / n
    root = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return ((p + z**2 / (2 * n) - root) / (1 + z**2 / n), (p + z**2 / (2 * n) + root) / (1 + z**2 / n))


@pytest.mark.parametrize(
    ("k", "n", "published"),
    [(0, 10, (0.0, 0.2775)), (5, 10, (0.2366, 0.7634)), (10, 10, (0.7225, 1.0))],
)
def test_wilson_interval_matches_the_formula_and_published_values(k, n, published):
    low, high = wilson_interval(k, n)
    expected = wilson_by_formula(k, n)
    assert low == pytest.approx(expected[0], abs=1e-12) and high == pytest.approx(expected[1], abs=1e-12)
    assert (round(low, 4), round(high, 4)) == published
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_interval_widens_with_z_and_rejects_bad_counts():
    assert wilson_interval(5, 10, z=2.576)[0] < wilson_interval(5, 10)[0]
    with pytest.raises(ValueError, match=r"^n: expected at least one episode, got 0$"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match=r"^successes: expected 0\.\.10, got 11$"):
        wilson_interval(11, 10)


@pytest.mark.parametrize(
    ("a", "b", "published"),
    [  # Newcombe (1998), Statistics in Medicine 17:873, Table II, method 10
        ((56, 70), (48, 80), (0.0524, 0.3339)),
        ((9, 10), (3, 10), (0.1705, 0.8090)),
        ((5, 56), (0, 29), (-0.0381, 0.1926)),
        ((10, 10), (0, 20), (0.6791, 1.0)),
    ],
)
def test_difference_interval_matches_newcombes_published_values(a, b, published):
    low, high = difference_interval(*a, *b)
    assert (round(low, 4), round(high, 4)) == published
    mirrored = difference_interval(*b, *a)
    assert mirrored == pytest.approx((-high, -low), abs=1e-12)


def test_ordering_names_its_verdict_from_the_difference_interval():
    assert ordering("a > b", (56, 70), (48, 80))["verdict"] == "supported"
    assert ordering("b > a", (48, 80), (56, 70))["verdict"] == "contradicted"
    tied = ordering("a > b", (5, 56), (0, 29))
    assert tied["verdict"] == "not separated"
    assert tied["a"]["successes"] == 5 and tied["b"]["episodes"] == 29
    assert tied["difference"] == pytest.approx(5 / 56)
    # two rates whose Wilson intervals overlap can still be separated by the difference interval
    overlapping = ordering("a > b", (62, 400), (38, 400))
    assert wilson_interval(62, 400)[0] < wilson_interval(38, 400)[1]
    assert overlapping["verdict"] == "supported"


def test_eval_config_defaults_and_seeds():
    config = EvalConfig(EnvConfig("insertion", cameras=["top", "angle"]))
    assert (config.env.control_hz, config.episodes, config.seed, config.num_envs) == (50, 50, 1000, 1)
    assert config.env.cameras == ("top", "angle") and config.env.image_size == (480, 640)
    assert config.input_size is None  # the policy sees the rendered size
    assert config.steps == 400 and EvalConfig(EnvConfig("insertion", control_hz=100)).steps == 800
    assert config.seeds[:2] == [1000, 1001] and len(config.seeds) == 50
    assert EvalConfig(EnvConfig("insertion", seed=3)).env.seed is None  # episodes have their own seeds


def test_eval_config_from_training_info_takes_the_data_settings():
    recorded = EnvConfig(
        "transfer_cube",
        control_hz=100,
        cameras=("top", "angle"),
        image_size=(480, 640),
        render=RenderConfig.fast(),
        physics="current",
    )
    info = {"env": recorded, "cameras": ("top",), "input_size": (240, 320), "policy": "act"}
    config = EvalConfig.from_training_info(info, episodes=3)
    assert (config.env.task, config.env.control_hz, config.episodes) == ("transfer_cube", 100, 3)
    assert (config.env.cameras, config.input_size, config.env.render.is_fast, config.env.physics) == (
        ("top",),
        (240, 320),
        True,
        "current",
    )
    assert config.env == recorded.replace(cameras=("top",))  # rendered at the recorded size
    at_50 = EvalConfig.from_training_info(info, env=config.env.replace(control_hz=50), episodes=3)
    assert at_50 == dataclasses.replace(config, env=config.env.replace(control_hz=50))
    assert at_50.steps == 400


@pytest.mark.parametrize(
    ("env_overrides", "overrides", "message"),
    [
        ({"task": "stack"}, {}, r"^task: unknown task 'stack'"),
        ({"control_hz": 30}, {}, r"^control_hz: 30 is not supported; allowed: \[50, 100\]$"),
        ({"mode": "ee"}, {}, r"^env\.mode: policies act in joint mode, got 'ee'$"),
        ({}, {"env": "transfer_cube"}, r"^env: expected an EnvConfig, got str$"),
        ({}, {"episodes": 0}, r"^episodes: expected an integer >= 1, got 0$"),
        ({}, {"seed": -1}, r"^seed: expected an integer in 0\.\.2\*\*32 - episodes, got -1$"),
        ({"cameras": ("top", "roof")}, {}, r"^cameras: unknown camera\(s\) \['roof'\]"),
        ({"image_size": (0, 64)}, {}, r"^image_size: expected two positive integers"),
        ({}, {"input_size": (0, 64)}, r"^input_size: expected None or two positive integers"),
        ({"physics": "mjx"}, {}, r"^physics: unknown profile 'mjx'"),
        ({}, {"num_envs": 0}, r"^num_envs: expected an integer >= 1, got 0$"),
        ({}, {"temporal_ensemble": -0.1}, r"^temporal_ensemble: expected None or a number >= 0, got -0\.1$"),
        ({"render": "fast"}, {}, r"^render: expected a RenderConfig, got str$"),
        ({}, {"show_progress": "yes"}, r"^show_progress: expected True or False, got 'yes'$"),
    ],
)
def test_eval_config_errors_name_the_field(env_overrides, overrides, message):
    with pytest.raises(ValueError, match=message) as error:
        EvalConfig(**{"env": EnvConfig(**{"task": "transfer_cube", **env_overrides}), **overrides})
    assert "\n" not in str(error.value)
