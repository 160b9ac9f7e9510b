"""A flag of the other family (or suite) is a one-line error naming the flag, never ignored."""

import argparse

import pytest

from aloha_gpa.cli import main
from aloha_gpa.cli.scope import FlagScope


def test_a_scoped_flag_says_whom_it_applies_to_and_is_rejected_elsewhere():
    parser = argparse.ArgumentParser(prog="p")
    scope = FlagScope()
    scope.add(parser, "--chunk-size", owner="chunk policies", type=int, help="actions per chunk")
    scope.add(parser, "--fast", owner="ALOHA tasks", action="store_true", help="quick")
    assert "chunk policies only: actions per chunk" in parser.format_help()
    scope.reject_others(parser.parse_args(["--chunk-size", "5"]), {"chunk policies"}, "act is for chunk")
    scope.reject_others(parser.parse_args([]), set(), "nothing given")
    with pytest.raises(ValueError, match=r"^--fast: applies to ALOHA tasks only; rvt2 is a keyframe policy$"):
        scope.reject_others(parser.parse_args(["--fast"]), {"chunk policies"}, "rvt2 is a keyframe policy")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["generate", "--task", "transfer_cube", "--variations", "1"],
            "--variations: applies to Panda tasks only; transfer_cube is an ALOHA task",
        ),
        (
            ["generate", "--task", "meat_off_grill", "--noise", "0.01"],
            "--noise: applies to ALOHA tasks only; meat_off_grill is a Panda task",
        ),
        (
            ["generate", "--task", "meat_off_grill", "--physics", "current"],
            "--physics: applies to ALOHA tasks only; meat_off_grill is a Panda task",
        ),
        (
            ["eval", "--oracle", "--task", "meat_off_grill", "--hz", "50"],
            "--hz: applies to ALOHA tasks only; --oracle replays the scripted demos of meat_off_grill",
        ),
        (
            ["eval", "--oracle", "--task", "insertion", "--tasks", "open_drawer"],
            "--tasks: applies to keyframe policies only; --oracle replays the scripted demos of insertion",
        ),
        (
            ["fps", "--policies", "rvt2", "--input-size", "64x64"],
            "--input-size: applies to chunk policies only; --policies rvt2 has none",
        ),
        (
            ["train", "--resume", "runs/x", "--lr", "0.1"],
            "--lr: a resumed run keeps its configuration; --resume takes only --steps and --bf16",
        ),
        (
            ["train", "--resume", "runs/x", "--tasks", "open_drawer"],
            "--tasks: a resumed run keeps its configuration; --resume takes only --steps and --bf16",
        ),
    ],
)
def test_flags_of_the_other_family_are_one_line_errors(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    assert capsys.readouterr().err == f"aloha-gpa: error: {message}\n"
    assert not (tmp_path / "data").exists()


def test_pretrain_grasp_rejects_the_flags_of_the_datas_family(tmp_path, capsys):
    folder = tmp_path / "aloha"
    folder.mkdir()
    assert main(["pretrain-grasp", "--data", str(folder), "--tasks", "open_drawer"]) == 1
    expected = f"--tasks: applies to keyframe policies only; --data {folder} is for chunk policies"
    assert capsys.readouterr().err == f"aloha-gpa: error: {expected}\n"
