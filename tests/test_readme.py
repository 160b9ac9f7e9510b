"""The README's usage example runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_usage_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    assert namespace["time_step"].last()
    assert namespace["info"]["stage"] == 0
    assert namespace["observation"]["images"]["top"].shape == (240, 320, 3)
    assert namespace["env"].task.image_size == (240, 320)
