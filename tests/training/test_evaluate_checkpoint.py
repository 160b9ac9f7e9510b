"""A trained checkpoint through ``aloha-gpa eval`` (with a rerun recording) and ``aloha-gpa fps``."""

import json

from aloha_gpa import precision
from aloha_gpa.cli import main as cli
from aloha_gpa.envs import RenderConfig
from aloha_gpa.training import make_train_config, train

from .conftest import ENV


def test_eval_of_a_checkpoint_writes_results_and_a_recording(data_folder, tmp_path, capsys):
    run = tmp_path / "run"
    train(make_train_config("act", data_folder, run, preset="smoke", steps=2), show_progress=False)
    out, recording = tmp_path / "eval", tmp_path / "rollout.rrd"
    argv = ["eval", "--checkpoint", str(run), "--episodes", "1", "--out", str(out), "--rerun", str(recording)]
    assert cli(argv) == 0
    printed = capsys.readouterr().out
    assert "1 touch" in printed and str(out / "eval_info.json") in printed
    info = json.loads((out / "eval_info.json").read_text())
    # rendered in the recording's env (size and look) for the policy's input size (here the same)
    assert info["config"]["env"] == ENV.to_dict() and info["config"]["input_size"] == [60, 80]
    assert RenderConfig(**info["config"]["env"]["render"]).is_fast
    assert len(info["episodes"]) == 1 and info["episodes"][0]["steps"] == 400
    assert recording.stat().st_size > 0


def test_fps_command_prints_one_row_per_policy_and_precision(capsys):
    argv = ["fps", "--policies", "act", "--preset", "cpu", "--input-size", "64x64", "--iterations", "1"]
    assert cli([*argv, "--threads", "1", "--precision", "fp32", "bf16"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("act ")]
    assert len(rows) == 2 and "fp32" in rows[0] and "bf16" in rows[1] and "GFLOP/chunk" in rows[0]


def test_fps_command_measures_bf16_by_default_only_where_it_is_native(capsys, monkeypatch):
    argv = ["fps", "--policies", "act", "--preset", "cpu", "--input-size", "64x64", "--iterations", "1"]
    monkeypatch.setattr(precision, "native_bf16", lambda device=None: False)
    assert cli([*argv, "--threads", "1"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("act ")]
    assert len(rows) == 1 and "fp32" in rows[0] and "bf16 is emulated here" in out


def test_fps_command_times_compiled_against_eager(capsys):
    argv = ["fps", "--policies", "act", "--preset", "cpu", "--input-size", "64x64", "--iterations", "1"]
    assert cli([*argv, "--threads", "1", "--precision", "fp32", "--compile"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("act ")]
    assert len(rows) == 2 and "eager" in rows[1] and "compiled" in rows[1] and "compiling took" in rows[1]
    assert cli(["fps", "--policies", "c2f_ram", "--compile"]) == 1
    assert "--compile: applies to chunk policies only; --policies c2f_ram has none" in capsys.readouterr().err


def test_fps_command_rejects_unknown_policies(capsys):
    assert cli(["fps", "--policies", "bc"]) == 1
    assert "--policies: unknown policy 'bc'" in capsys.readouterr().err
