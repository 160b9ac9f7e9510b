"""`make demo` and `make demo-quick` end to end (slow: minutes), on reduced budgets."""

import json

import pytest

from aloha_gpa import demo
from aloha_gpa.data import folders


@pytest.mark.slow
def test_quick_demo_runs_the_whole_loop(tmp_path, capsys):
    demo.main(["--quick", "--out", str(tmp_path), "--demos", "3", "--steps", "5", "--episodes", "1"])
    printed = capsys.readouterr().out
    assert "$ aloha-gpa fps" in printed and "done in" in printed
    for policy in ("act", "gpa_ram"):
        info = json.loads((tmp_path / "eval" / policy / "eval_info.json").read_text())
        assert len(info["episodes"]) == 1
        assert info["config"]["env"]["task"] == "transfer_cube"  # EvalConfig.to_dict nests the EnvConfig
        assert (tmp_path / "runs" / policy / "checkpoints" / "last" / "model.safetensors").is_file()
    assert (tmp_path / "gpa_ram_rollouts.rrd").stat().st_size > 0
    recorded = sorted(p.name for p in (tmp_path / "transfer_cube_50hz").glob(folders.EPISODE_GLOB))
    assert recorded == sorted(folders.episode_filename(i) for i in range(3))


@pytest.mark.slow
def test_learning_demo_trains_and_evaluates_act(tmp_path, capsys):
    """The default demo's path on a reduced budget (its success is measured in the README)."""
    demo.main(["--out", str(tmp_path), "--demos", "2", "--steps", "5", "--episodes", "1"])
    printed = capsys.readouterr().out
    assert "$ aloha-gpa train --policy act" in printed and "--preset cpu" in printed and "done in" in printed
    info = json.loads((tmp_path / "eval" / "act" / "eval_info.json").read_text())
    assert len(info["episodes"]) == 1 and info["config"]["input_size"] == [120, 160]
    run = tmp_path / "runs" / "act" / "checkpoints" / "last"
    assert json.loads((run / "config.json").read_text())["step"] == 5
