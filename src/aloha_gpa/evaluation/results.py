"""What every evaluation shares, whichever the family: its first seed and its summary file's name."""

INFO_FILE = "eval_info.json"
"""Name of the file :meth:`EvalResult.write` writes."""

EVAL_SEED = 1000
"""Seed of the first evaluation episode (episode ``i`` uses ``EVAL_SEED + i``), ACT's and the
benchmarks' convention; demonstrations are recorded from seed 0 upwards."""
