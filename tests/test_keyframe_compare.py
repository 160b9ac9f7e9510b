"""``benchmarks/keyframe_compare.py`` evaluates only runs that reached their step budget."""

import argparse
import json

import pytest
from benchmarks import keyframe_compare
from tests.test_aloha_table import fake_run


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


def test_a_policy_without_a_run_keeps_its_earlier_row(tmp_path):
    """Run folders do not survive a new machine; the committed comparison keeps their rows."""
    results = tmp_path / "results"
    args = argparse.Namespace(
        policies=["rvt2", "c_ram"], tasks=["open_drawer"], episodes=2, demos=3, preset="smoke"
    )
    args.results = results
    identity = {
        "protocol": keyframe_compare.PROTOCOL,
        "preset": "smoke",
        "sizes": keyframe_compare.preset_keyframe_model("smoke"),
        "demos_per_task": 3,
        "episodes_per_task": 2,
        "first_seed": keyframe_compare.EVAL_SEED,
    }
    summary = {"average_rate": 0.5, "pooled": {"successes": 1, "episodes": 2}}
    earlier = {"rvt2": {"steps": 4, "evaluation": summary}, "c_ram": {"steps": 1}}
    results.mkdir()
    (results / "keyframe_compare.json").write_text(
        json.dumps(
            {
                **identity,
                "machine": {"cpu": "elsewhere"},
                "policies": earlier,
                "detector": {"position_error_mm": 9.0},
                "latency": [{}],
            }
        )
    )
    run = tmp_path / "root" / "runs" / "c_ram"
    fake_run(run, 4, 4)
    (run / "config.json").write_text(json.dumps({"train": {"steps": 4, "batch_size": 2, "bf16": False}}))
    (run / "metrics.jsonl").write_text('{"step": 4, "loss": 1.5, "time_s": 8.0}\n')
    payload = keyframe_compare.table(tmp_path / "root", args, latency=[])
    assert payload["policies"]["rvt2"] == {"machine": {"cpu": "elsewhere"}, **earlier["rvt2"]}  # kept
    fresh = payload["policies"]["c_ram"]  # rebuilt from its run
    assert fresh["steps"] == 4 and fresh["seconds_per_step"] == 2.0 and fresh["evaluation"] is None
    assert fresh["bf16"] is False and fresh["machine"] == keyframe_compare.machine()
    assert payload["detector"] == {"position_error_mm": 9.0} and payload["latency"] == [{}]

    args.demos = 20  # another experiment: its rows and detector are not kept, the latency is
    other = keyframe_compare.table(tmp_path / "root", args, latency=[])
    assert list(other["policies"]) == ["c_ram"] and other["detector"] is None and other["latency"] == [{}]
    args.demos = 3
    earlier_protocol = {**identity, "protocol": keyframe_compare.PROTOCOL - 1, "policies": earlier}
    (results / "keyframe_compare.json").write_text(json.dumps(earlier_protocol))
    assert list(keyframe_compare.table(tmp_path / "root", args, latency=[])["policies"]) == ["c_ram"]

    # one policy's latency rows replace its own, the others' stay
    old = [{"policy": p, "preset": "cpu", "precision": "fp32", "median_ms": 9.0} for p in ("rvt2", "c_ram")]
    (results / "keyframe_compare.json").write_text(json.dumps({**earlier_protocol, "latency": old}))
    fresh_latency = [{**old[0], "median_ms": 5.0}]
    merged = keyframe_compare.table(tmp_path / "root", args, latency=fresh_latency)["latency"]
    assert merged == [fresh_latency[0], old[1]]


def test_runs_and_their_detector_train_in_fp32_on_every_machine(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(keyframe_compare, "run_command", lambda argv, threads, log: ran.append(argv))
    args = argparse.Namespace(policies=["gpa_rvt2"], tasks=["open_drawer"], steps=10, jobs=1, preset="smoke")
    keyframe_compare.pretrain(tmp_path, args)
    keyframe_compare.train(tmp_path, args)
    assert [argv[0] for argv in ran] == ["pretrain-grasp", "train"]
    assert all(argv[-1] == "--no-bf16" for argv in ran)  # rows from bf16-native machines compare


def test_the_offline_stage_measures_each_trained_run_once_and_its_row_carries_it(tmp_path, monkeypatch):
    measured = []

    def per_task(model, files):
        measured.append((model, files))
        return {"open_drawer": {"pipeline_within_1cm": 0.5, "coarse_in_zoom_reach": 1.0}}

    monkeypatch.setattr(keyframe_compare, "load_policy", lambda checkpoint: (checkpoint, {}))
    monkeypatch.setattr(keyframe_compare, "training_files", lambda run: [run / "episode_0.hdf5"])
    monkeypatch.setattr(keyframe_compare, "offline_metrics_per_task", per_task)
    args = argparse.Namespace(policies=["rvt2"])
    run = tmp_path / "runs" / "rvt2"
    fake_run(run, 3000, 6000)
    with pytest.raises(RuntimeError, match="stopped early"):  # a run short of its budget is not measured
        keyframe_compare.offline(tmp_path, args)
    (run / "checkpoints" / "last" / "trainer.json").write_text('{"step": 6000}')
    keyframe_compare.offline(tmp_path, args)
    keyframe_compare.offline(tmp_path, args)  # measured once
    assert measured == [(run / "checkpoints" / "last", [run / "episode_0.hdf5"])]
    (run / "config.json").write_text(json.dumps({"train": {"steps": 6000, "batch_size": 8, "bf16": False}}))
    (run / "metrics.jsonl").write_text('{"step": 6000, "loss": 1.5, "time_s": 8.0}\n')
    row = keyframe_compare.policy_row(tmp_path, run, "rvt2", episodes=2)
    assert row["offline"]["open_drawer"]["pipeline_within_1cm"] == 0.5


def test_the_papers_orderings_are_judged_on_pooled_episodes_where_both_rows_exist():
    def row(*successes):  # an evaluation summary as keyframe_eval writes it (the fields that matter)
        return {"evaluation": {"pooled": {"successes": sum(successes), "episodes": 50 * len(successes)}}}

    rows = {"c2f_ram": row(40, 22), "c_ram": row(20, 10), "rvt2": row(1, 2), "gpa_rvt2": {"evaluation": None}}
    (claim,) = keyframe_compare.orderings(rows)  # gpa_rvt2 is not evaluated, gpa_c2f_ram has no row
    assert claim["claim"] == "c2f_ram >= c_ram" and claim["verdict"] == "supported"
    assert (claim["a"]["successes"], claim["a"]["episodes"]) == (62, 100)
    assert (claim["b"]["successes"], claim["b"]["episodes"]) == (30, 100)
    rows["gpa_rvt2"] = row(0, 1)
    verdicts = {c["claim"]: c["verdict"] for c in keyframe_compare.orderings(rows)}
    assert verdicts == {"gpa_rvt2 >= rvt2": "not separated", "c2f_ram >= c_ram": "supported"}
