"""Recording: files and manifest, determinism, retries, and resuming after a killed worker."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from aloha_gpa.data import folders, read_episode, read_recording, summarize_episode
from aloha_gpa.data.chunk.generate import GenerateConfig, generate, rollout_scripted
from aloha_gpa.data.workers import _renderer_threads
from aloha_gpa.envs import EnvConfig

from .conftest import SMALL, assert_same_episode, small_config


def same_files(a, b):
    names = sorted(p.name for p in a.glob("episode_*.hdf5"))
    assert names == sorted(p.name for p in b.glob("episode_*.hdf5"))
    for name in names:
        assert_same_episode(read_episode(a / name), read_episode(b / name))
    return names


def test_recording_writes_episodes_and_manifest(recorded):
    out, manifest = recorded
    names = sorted(p.name for p in out.iterdir())
    assert names == ["episode_0.hdf5", "episode_1.hdf5", "manifest.json"]  # ACT's file names
    assert names[:2] == [folders.episode_filename(i) for i in range(2)]
    episode = read_episode(out / "episode_1.hdf5")
    assert len(episode) == 400 and list(episode.images) == ["top", "left_wrist"]
    assert episode.images["top"].shape == (400, *SMALL, 3)
    assert episode.info.success and episode.info.max_stage == 4 and episode.reward.max() == 4
    assert episode.info.physics == "act2023" and episode.info.seed == 1
    np.testing.assert_array_equal(episode.info.grasp_steps["right"], [152])
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(manifest))
    assert [e["seed"] for e in on_disk["episodes"]] == [0, 1]
    assert on_disk["stage_rates"] == {">=1": 1.0, ">=2": 1.0, ">=3": 1.0, ">=4": 1.0}
    assert on_disk["failed_seeds"] == [] and on_disk["env"]["physics"] == "act2023"
    assert on_disk["env"] == small_config(out).env.to_dict()
    assert read_recording(out).env == small_config(out).env
    assert set(on_disk["versions"]) >= {"mujoco", "dm-control", "aloha-gpa"}


def test_same_seed_gives_identical_actions_and_images(tmp_path, recorded):
    out, _ = recorded
    generate(small_config(tmp_path / "again"), show_progress=False)
    same_files(out, tmp_path / "again")


def test_failures_are_retried_with_the_next_unused_seed(tmp_path):
    current = EnvConfig("transfer_cube", control_hz=50, physics="current")
    successes = [s for s in range(30) if rollout_scripted(current, s).success][:2]
    config = small_config(tmp_path, physics="current", cameras=("top",))
    manifest = generate(config, show_progress=False)
    assert [e["seed"] for e in manifest["episodes"]] == successes
    assert manifest["failed_seeds"] == [s for s in range(successes[-1]) if s not in successes]
    assert manifest["seeds_tried"][: successes[-1] + 1] == list(range(successes[-1] + 1))


def test_keep_failures_writes_consecutive_seeds(tmp_path):
    config = small_config(tmp_path, physics="current", cameras=("top",), episodes=3, keep_failures=True)
    manifest = generate(config, show_progress=False)
    assert [e["seed"] for e in manifest["episodes"]] == [0, 1, 2]
    current = EnvConfig("transfer_cube", control_hz=50, physics="current")
    expected = [rollout_scripted(current, s).success for s in range(3)]
    assert [summarize_episode(tmp_path / e["file"]).info.success for e in manifest["episodes"]] == expected


def test_parallel_workers_give_the_same_files(tmp_path, recorded):
    out, _ = recorded
    generate(small_config(tmp_path, workers=2), show_progress=False)
    same_files(out, tmp_path)


def test_bad_config_names_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"compression: 'zip'; allowed: \['none', 'lzf', 'gzip'\]"):
        GenerateConfig(env=EnvConfig("transfer_cube"), out=tmp_path, compression="zip")
    with pytest.raises(ValueError, match="control_hz: 30"):
        GenerateConfig(env=EnvConfig("transfer_cube", control_hz=30), out=tmp_path)
    with pytest.raises(ValueError, match=r"env\.mode: episodes are recorded in joint mode, got 'ee'"):
        GenerateConfig(env=EnvConfig("transfer_cube", mode="ee"), out=tmp_path)
    with pytest.raises(ValueError, match="env: expected an EnvConfig, got str"):
        GenerateConfig(env="transfer_cube", out=tmp_path)


def test_killed_recording_resumes_to_the_same_result(tmp_path, recorded):
    """Kill the recorder mid-episode (after the first file), rerun: same files as a clean run."""
    reference, _ = recorded
    out = tmp_path / "resumed"
    arguments = "generate --task transfer_cube --episodes 2 --cameras top left_wrist --image-size 24x32"
    command = [sys.executable, "-m", "aloha_gpa.cli", *arguments.split(), "--fast-render", "--out", str(out)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (out / "episode_0.hdf5").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert (out / "episode_0.hdf5").exists() and not (out / "manifest.json").exists()
    first_written = os.stat(out / "episode_0.hdf5").st_mtime_ns
    # What a crash elsewhere could leave: a stale temporary file and a corrupt episode.
    (out / "episode_1.hdf5.tmp-4242").write_bytes(b"partial")
    (out / "episode_1.hdf5").write_bytes((out / "episode_0.hdf5").read_bytes()[:5000])

    rerun = subprocess.run(command, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    assert not list(out.glob("*.tmp-*"))
    assert os.stat(out / "episode_0.hdf5").st_mtime_ns == first_written  # kept, not redone
    manifest = json.loads((out / "manifest.json").read_text())
    assert [e["kept_from_earlier_run"] for e in manifest["episodes"]] == [True, False]
    assert same_files(reference, out) == ["episode_0.hdf5", "episode_1.hdf5"]


def test_a_one_core_worker_rasterises_in_its_own_thread():
    """llvmpipe's LP_NUM_THREADS per worker: 0 (no helper thread) with one core, else its cores."""
    assert [_renderer_threads(cores) for cores in (0, 1, 2, 4)] == [0, 0, 2, 4]
