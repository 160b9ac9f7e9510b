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


def test_readme_panda_example_runs():
    """The Panda suite's example: a scripted demo, then its keyframes replayed through gymnasium."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    panda = [block for block in blocks if "Panda-MeatOffGrill-v0" in block]
    assert len(panda) == 1, "README has no Panda example"
    namespace: dict = {}
    exec(compile(panda[0], str(README), "exec"), namespace)
    assert namespace["script"].success
    assert namespace["info"]["is_success"] and namespace["info"]["description"].startswith("take the steak")
    assert namespace["observation"]["point_cloud"]["front"].shape == (128, 128, 3)


def test_readme_keyframe_policy_example_runs():
    """The keyframe policies' example: one predicted keyframe executed in the keyframe environment."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    keyframe = [block for block in blocks if "KeyframePolicy(" in block]
    assert len(keyframe) == 1, "README has no keyframe policy example"
    namespace: dict = {}
    exec(compile(keyframe[0], str(README), "exec"), namespace)
    assert namespace["prediction"].coarse_views.shape == (1, 3, 10, 16, 16)
    assert namespace["action"].shape == (9,)
    assert namespace["info"]["keyframe"] == 1
