"""What every evaluation writes, whichever the family: the summary file's name in an evaluation folder."""

INFO_FILE = "eval_info.json"
"""Name of the file :meth:`EvalResult.write` writes."""
