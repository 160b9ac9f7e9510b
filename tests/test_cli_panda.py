"""`aloha-gpa` on the Panda suite: generate, inspect, view and the keyframe oracle's eval."""

import contextlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from aloha_gpa.cli import main
from aloha_gpa.data.keyframe.episode import read_keyframe_episode

RERUN = Path(sys.executable).with_name("rerun")


def run(argv, capsys) -> tuple[int | str | None, str, str]:
    """Run the CLI: (exit status or SystemExit's message, stdout, stderr)."""
    try:
        status = main([str(arg) for arg in argv])
    except SystemExit as exit_:
        status = exit_.code
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def error_message(status, err) -> str:
    """The one error line, whether it came as SystemExit's message or on stderr with status 1."""
    if isinstance(status, str):
        return status
    assert status == 1, status
    return err


def generate_args(out, *extra):
    return ["generate", "--task", "meat_off_grill", "--out", out, "--cameras", "front", *extra]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """`generate --episodes 2 --cameras front --image-size 64x64`: its folder and what it printed."""
    out = tmp_path_factory.mktemp("cli") / "meat"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        status = main([*generate_args(str(out), "--episodes", "2", "--image-size", "64x64")])
    assert status == 0
    return out, stdout.getvalue()


def test_generate_writes_the_files_and_prints_a_summary(generated):
    """Two keyframe files and the manifest, recorded with the front camera at 64x64, and a summary."""
    out, printed = generated
    assert sorted(p.name for p in out.iterdir()) == ["episode_0.hdf5", "episode_1.hdf5", "manifest.json"]
    episodes = [read_keyframe_episode(out / f"episode_{i}.hdf5") for i in range(2)]
    assert [e.variation for e in episodes] == [0, 1] and [e.seed for e in episodes] == [0, 1]
    assert all(e.cameras == ("front",) and e.env["image_size"] == [64, 64] for e in episodes)
    assert all(not e.env["render"]["shadows"] for e in episodes)  # the Panda suite records fast
    with h5py.File(out / "episode_0.hdf5") as file:
        assert file["frames/rgb/front"].shape[1:] == (64, 64, 3)
    lines = printed.splitlines()
    assert lines[0].startswith(f"wrote 2 episodes to {out} (") and lines[0].endswith("variations [0, 1]")
    counts = sorted(len(e.keyframe_steps) for e in episodes)
    assert f"keyframes per episode: {counts[0]}..{counts[-1]}" in lines
    assert "scripted success: 100% of 2 seeds tried" in lines
    assert lines[-1].endswith(f"manifest: {out / 'manifest.json'}")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["variations"] == [0, 1] and manifest["env"]["cameras"] == ["front"]


def test_generate_variations_1_records_only_variation_1(tmp_path, capsys):
    """--variations 1: both episodes demonstrate variation 1."""
    out = tmp_path / "steak"
    status, printed, _ = run(
        generate_args(out, "--episodes", "2", "--image-size", "32x32", "--variations", "1"), capsys
    )
    assert status == 0
    assert [read_keyframe_episode(out / f"episode_{i}.hdf5").variation for i in range(2)] == [1, 1]
    assert printed.splitlines()[0].endswith("variations [1]")


def test_generate_variation_out_of_range_is_a_one_line_error(tmp_path, capsys):
    """--variations 7 on a two-variation task: one line naming variations, nothing written."""
    out = tmp_path / "out"
    status, _, err = run(generate_args(out, "--episodes", "2", "--variations", "7"), capsys)
    message = error_message(status, err).strip()
    assert message == "aloha-gpa: error: variations: expected values in [0, 2) for meat_off_grill, got [7]"
    assert not out.exists()


def test_generate_non_integer_variation_names_variations(tmp_path, capsys):
    """--variations abc: a one-line error naming variations."""
    status, _, err = run(generate_args(tmp_path / "out", "--variations", "abc"), capsys)
    message = error_message(status, err)
    assert "variations" in message and "\n" not in message.strip()


def test_generate_zero_episodes_is_an_error(tmp_path, capsys, monkeypatch):
    """--episodes 0: a one-line error naming episodes, and no recording starts."""

    def must_not_record(config, **_):
        raise AssertionError(f"recording started with episodes={config.episodes}")

    monkeypatch.setattr("aloha_gpa.data.keyframe.generate.generate_keyframes", must_not_record)
    status, _, err = run(generate_args(tmp_path / "out", "--episodes", "0"), capsys)
    assert "episodes" in error_message(status, err)


def test_inspect_prints_one_row_per_keyframe_file(generated, capsys):
    """inspect DIR: a header, one row per file with its variation, seed and keyframe steps, a total."""
    out, _ = generated
    status, printed, _ = run(["inspect", out], capsys)
    assert status == 0
    lines = printed.splitlines()
    assert lines[0].split()[:4] == ["file", "task", "var", "seed"] and lines[0].split()[-1] == "keyframes"
    for index in range(2):
        episode = read_keyframe_episode(out / f"episode_{index}.hdf5")
        rows = [line for line in lines if line.startswith(f"episode_{index}.hdf5 ")]
        assert len(rows) == 1
        fields = rows[0].split()
        assert fields[1:4] == ["meat_off_grill", str(episode.variation), str(episode.seed)]
        assert rows[0].endswith(str(episode.keyframe_steps.tolist()))
    assert lines[-1].startswith("2 keyframe episodes, ")


@pytest.mark.skipif(not RERUN.exists(), reason="no rerun executable beside the venv's python")
def test_view_save_writes_a_recording_that_rerun_verifies(generated, tmp_path, capsys):
    """view EPISODE --save OUT.rrd writes a file `rerun rrd verify` accepts."""
    out, _ = generated
    recording = tmp_path / "episode_0.rrd"
    status, printed, _ = run(["view", out / "episode_0.hdf5", "--save", recording], capsys)
    assert status == 0 and printed.strip() == f"wrote {recording}"
    assert recording.stat().st_size > 0
    result = subprocess.run([RERUN, "rrd", "verify", recording], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_eval_oracle_replays_the_panda_demos(tmp_path, capsys, monkeypatch):
    """eval --oracle --task meat_off_grill: every demo's keyframes replay to success; eval_info.json."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "eval"
    status, printed, err = run(
        ["eval", "--oracle", "--task", "meat_off_grill", "--episodes", "2", "--out", out], capsys
    )
    assert status == 0, err
    assert "2/2 replays succeed" in printed
    assert f"eval_info.json: {out / 'eval_info.json'}" in printed
    info = json.loads((out / "eval_info.json").read_text())
    assert info["task"] == "meat_off_grill" and info["policy"] == "keyframe_oracle"
    assert info["summary"]["rate"] == 1.0 and info["summary"]["episodes"] == 2
    assert [e["variation"] for e in info["episodes"]] == [0, 1]
    assert all(e["success"] and e["failure"] == "" for e in info["episodes"])


@pytest.mark.parametrize(
    ("damage", "field"),
    [("missing tcp_pose", "low_dim/tcp_pose"), ("no camera depth", "frames/depth/front")],
)
def test_inspect_a_malformed_keyframe_file_is_a_one_line_error(generated, tmp_path, capsys, damage, field):
    """inspect on a keyframe file with a missing dataset: one line naming the file and the field."""
    out, _ = generated
    path = tmp_path / "episode_0.hdf5"
    shutil.copy(out / "episode_0.hdf5", path)
    with h5py.File(path, "r+") as file:
        del file["low_dim/tcp_pose" if damage == "missing tcp_pose" else "frames/depth/front"]
    status, _, err = run(["inspect", path], capsys)
    message = error_message(status, err).strip()
    assert "\n" not in message and f"{path}: {field}: expected a dataset" in message
