"""`aloha-gpa eval`: the --oracle path and one-line errors."""

import json

import pytest

from aloha_gpa.cli import main


def test_eval_oracle_writes_eval_info(tmp_path, capsys):
    out = tmp_path / "eval"
    rc = main(
        ["eval", "--oracle", "--task", "transfer_cube", "--episodes", "1", "--seed", "3", "--out", str(out)]
    )
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    info = json.loads((out / "eval_info.json").read_text())
    assert info["config"]["env"]["cameras"] == [] and info["config"]["seed"] == 3
    assert info["summary"]["episodes"] == 1 and info["summary"]["success"]["successes"] == 1
    assert "4 transfer" in captured.out and f"eval_info.json: {out / 'eval_info.json'}" in captured.out


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (
            ["--oracle", "--task", "transfer_cube", "--episodes", "0"],
            "episodes: expected an integer >= 1, got 0",
        ),
        (["--oracle"], "--oracle needs --task"),
        (
            ["--oracle", "--task", "insertion", "--compile"],
            "--temporal-ensemble and --compile apply to --checkpoint only",
        ),
        (["--checkpoint", "missing-run"], "missing-run: no such run or checkpoint folder"),
    ],
)
def test_eval_errors_are_one_line(tmp_path, monkeypatch, capsys, arguments, message):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", *arguments]) == 1
    err = capsys.readouterr().err
    assert err == f"aloha-gpa: error: {message}\n"
