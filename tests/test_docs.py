"""Every code block of the README and of docs/ runs as written.

Python blocks are executed, in a workspace that holds what they name (``data/transfer_cube_50hz``:
two tiny ALOHA demos; ``runs/act``: a smoke checkpoint; ``data/open_drawer``: one Panda demo).
Shell blocks are checked against the programs they call: every ``aloha-gpa`` command and each of
its flags exists, every ``python -m benchmarks.<name>`` names a benchmark that defines its flags,
every ``make`` target is in the Makefile.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from aloha_gpa.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(r"```(python|bash)\n(.*?)```", flags=re.DOTALL)


def blocks(language: str) -> list[tuple[str, int, str]]:
    """(page, block number, code) of every block in ``language``."""
    found = []
    for page in PAGES:
        code = [body for kind, body in BLOCK.findall(page.read_text()) if kind == language]
        found += [(str(page.relative_to(ROOT)), index, body) for index, body in enumerate(code)]
    return found


def block_id(block: tuple[str, int, str]) -> str:
    return f"{block[0]}#{block[1]}"


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A folder with the demos and the run the python blocks read."""
    root = tmp_path_factory.mktemp("docs")
    aloha = ["generate", "--task", "transfer_cube", "--episodes", "2", "--image-size", "60x80"]
    assert main([*aloha, "--fast-render", "--out", str(root / "data" / "transfer_cube_50hz")]) == 0
    train = ["train", "--policy", "act", "--data", str(root / "data" / "transfer_cube_50hz")]
    assert main([*train, "--preset", "smoke", "--steps", "2", "--out", str(root / "runs" / "act")]) == 0
    panda = ["generate", "--task", "open_drawer", "--episodes", "1", "--cameras", "front"]
    assert main([*panda, "--image-size", "64x64", "--out", str(root / "data" / "open_drawer")]) == 0
    (root / "my_tasks").mkdir()  # docs/extending.md's own task, the test suite's toy task
    shutil.copy(ROOT / "tests" / "envs" / "panda" / "toy_task.py", root / "my_tasks" / "touch_marker.py")
    return root


def check_aloha_example(namespace: dict) -> None:
    """An ALOHA episode held at its start pose, and a gymnasium reset."""
    assert namespace["time_step"].last() and namespace["info"]["stage"] == 0
    assert namespace["observation"]["images"]["top"].shape == (240, 320, 3)


def check_panda_example(namespace: dict) -> None:
    """A scripted Panda demo, its keyframes replayed to success through the keyframe env."""
    assert namespace["script"].success and namespace["info"]["is_success"]
    assert namespace["info"]["description"].startswith("take the steak")


CHECKS = {"README.md#0": check_aloha_example, "README.md#1": check_panda_example}
"""What a block must have shown, beyond running, by block id."""


def run_apart(code: str, folder: Path) -> str:
    """A block that changes the library's registries (``register_task``) runs in its own process."""
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=folder, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


@pytest.mark.parametrize("block", blocks("python"), ids=block_id)
def test_python_blocks_run(block, workspace, monkeypatch):
    monkeypatch.chdir(workspace)
    page, _, code = block
    if "register_task(" in code:
        assert run_apart(code, workspace).splitlines()[-1] == "True"  # the added task's demo replays
        return
    namespace: dict = {}
    exec(compile(code, page, "exec"), namespace)
    CHECKS.get(block_id(block), lambda namespace: None)(namespace)


def test_the_readme_examples_are_checked():
    ids = {block_id(block) for block in blocks("python")}
    assert set(CHECKS) <= ids


def commands(code: str) -> list[list[str]]:
    """The commands of a shell block, one per logical line (continuations joined, comments off)."""
    lines = code.replace("\\\n", " ").splitlines()
    return [shlex.split(line, comments=True) for line in lines if line.strip()]


def flags_of(words: list[str]) -> list[str]:
    return [word.split("=")[0].strip("[]") for word in words if word.lstrip("[").startswith("--")]


def subparsers() -> dict:
    action = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices


def check_aloha_gpa(words: list[str]) -> None:
    parsers = subparsers()
    assert words[1] in parsers, f"no command {words[1]!r}"
    known = set(parsers[words[1]]._option_string_actions)
    unknown = [flag for flag in flags_of(words) if flag not in known]
    assert not unknown, f"aloha-gpa {words[1]}: no flag {unknown}"


def check_benchmark(module: str, words: list[str]) -> None:
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin, f"no module {module}"
    source = Path(spec.origin).read_text()
    unknown = [flag for flag in flags_of(words) if f'"{flag}"' not in source]
    assert not unknown, f"{module}: no flag {unknown}"


@pytest.mark.parametrize("block", blocks("bash"), ids=block_id)
def test_shell_blocks_call_what_exists(block):
    makefile = (ROOT / "Makefile").read_text()
    for words in commands(block[2]):
        if words[0] == "for" or words[0] in ("done", "do"):
            continue
        words = words[1:] if words[0] == "do" else words
        if "aloha-gpa" in words:
            check_aloha_gpa(words[words.index("aloha-gpa") :])
        elif "-m" in words and words[words.index("-m") + 1].startswith("benchmarks."):
            at = words.index("-m") + 1
            check_benchmark(words[at], words[at:])
        elif "-m" in words and words[words.index("-m") + 1] == "aloha_gpa.cli":
            check_aloha_gpa(["aloha-gpa", *words[words.index("-m") + 2 :]])
        elif words[0] == "make":
            assert re.search(rf"^{words[1]}:", makefile, flags=re.M), f"no make target {words[1]}"
