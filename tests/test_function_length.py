"""No function or method in src/ is longer than MAX_LINES lines (decorators excluded, docstring included)."""

import ast
from pathlib import Path

MAX_LINES = 60
SOURCE = Path(__file__).resolve().parents[1] / "src"


def long_functions(root: Path = SOURCE, limit: int = MAX_LINES) -> list[str]:
    """``file:line name (N lines)`` for every function or method of ``root`` longer than ``limit``."""
    offenders = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > limit:
                    where = path.relative_to(root.parent)
                    offenders.append(f"{where}:{node.lineno} {node.name} ({length} lines)")
    return offenders


def test_the_check_counts_def_to_last_line(tmp_path):
    fits = "\n".join(f"    x{i} = {i}" for i in range(59))
    (tmp_path / "short.py").write_text(f"def fits():\n{fits}\n")  # 60 lines
    too_long = "\n".join(f"        x{i} = {i}" for i in range(60))
    (tmp_path / "long.py").write_text(f"class C:\n    async def method(self):\n{too_long}\n")  # 61 lines
    assert long_functions(tmp_path) == [f"{tmp_path.name}/long.py:2 method (61 lines)"]


def test_no_function_is_longer_than_the_limit():
    assert SOURCE.is_dir() and any(SOURCE.rglob("*.py"))
    offenders = long_functions()
    assert offenders == [], f"functions longer than {MAX_LINES} lines:\n" + "\n".join(offenders)
