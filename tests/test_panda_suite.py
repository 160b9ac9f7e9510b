"""``benchmarks/panda_suite.py``: the per-task columns of one seed, label ceilings included."""

from benchmarks import panda_suite


def test_one_seed_gives_every_scripted_column():
    row = panda_suite.scripted("meat_off_grill", 1)
    assert row["success"] == 1 and row["keyframes_match"] == 1 and row["keyframes"] == [8, 8]
    assert row["ceiling"] == {"successes": 1, "demos": 1}  # the cpu preset's coarse-to-fine views
    assert row["ceiling_coarse_only"]["demos"] == 1
