"""``benchmarks/keyframe_compare.py`` evaluates only runs that reached their step budget."""

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import keyframe_compare
from test_aloha_table import fake_run


def test_a_run_short_of_its_budget_is_not_evaluated(tmp_path, monkeypatch):
    evaluated = []
    monkeypatch.setattr(keyframe_compare, "run_command", lambda argv, threads, log: evaluated.append(argv))
    args = argparse.Namespace(policies=["rvt2"], tasks=["open_drawer"], episodes=2, jobs=1)
    fake_run(tmp_path / "runs" / "rvt2", 3000, 6000)  # stopped by SIGTERM halfway
    with pytest.raises(RuntimeError, match=r"runs/rvt2: trained to step 3000 of 6000 \(stopped early\)"):
        keyframe_compare.evaluate(tmp_path, args)
    assert evaluated == []
    (tmp_path / "runs" / "rvt2" / "checkpoints" / "last" / "trainer.json").write_text('{"step": 6000}')
    keyframe_compare.evaluate(tmp_path, args)
    assert len(evaluated) == 1 and evaluated[0][:3] == [
        "eval",
        "--checkpoint",
        str(tmp_path / "runs" / "rvt2" / "checkpoints" / "last"),
    ]
