"""Keyframe-policy latency: calls timed in turns, and one row per preset, precision and policy."""

import torch

from aloha_gpa.evaluation.keyframe.speed import keyframe_fps_rows
from aloha_gpa.evaluation.timing import interleaved_latencies

torch.set_num_threads(1)


def test_calls_are_timed_in_turns():
    order = []
    calls = {name: (lambda name=name: order.append(name)) for name in ("a", "b")}
    latencies = interleaved_latencies(calls, iterations=3, warmup=1)
    assert order == ["a", "b"] + ["a", "b"] * 3  # one warm-up each, then A B A B A B
    assert set(latencies) == {"a", "b"} and all(v.median_s >= 0 for v in latencies.values())


def test_rows_for_every_keyframe_policy():
    names = ["rvt2", "c2f_ram", "c_ram", "gpa_rvt2", "gpa_c2f_ram"]
    rows = keyframe_fps_rows(names, presets=["smoke"], precisions=["fp32", "bf16"], iterations=1, show=False)
    assert [(r["policy"], r["precision"]) for r in rows] == [(n, p) for p in ("fp32", "bf16") for n in names]
    assert all(r["median_ms"] > 0 and r["resolution"] == 16 and r["points"] == 512 for r in rows)
