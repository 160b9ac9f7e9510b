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


def test_eval_resumes_from_the_journal_in_its_out_folder(tmp_path, capsys):
    out = tmp_path / "eval"
    argv = ["eval", "--oracle", "--task", "transfer_cube", "--seed", "3", "--out", str(out)]
    assert main([*argv, "--episodes", "1"]) == 0, capsys.readouterr().err
    header, first = (out / "episodes.jsonl").read_text().splitlines()
    assert json.loads(header)["source"] == {"oracle": "transfer_cube"}
    assert main([*argv, "--episodes", "2"]) == 0, capsys.readouterr().err  # runs episode 1 only
    assert (out / "episodes.jsonl").read_text().splitlines()[:2] == [header, first]
    episodes = json.loads((out / "eval_info.json").read_text())["episodes"]
    assert [e["seed"] for e in episodes] == [3, 4]
    assert episodes[0]["seconds"] == json.loads(first)["seconds"]  # taken from the journal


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
            "--compile: applies to chunk policies only; --oracle replays the scripted demos of insertion",
        ),
        (["--checkpoint", "missing-run"], "missing-run: no such run or checkpoint folder"),
    ],
)
def test_eval_errors_are_one_line(tmp_path, monkeypatch, capsys, arguments, message):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", *arguments]) == 1
    err = capsys.readouterr().err
    assert err == f"aloha-gpa: error: {message}\n"
