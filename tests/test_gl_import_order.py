"""``import aloha_gpa`` works before and after MuJoCo has rendered with EGL (no triton/Mesa segfault)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_PRELUDE = """
import sys
import mujoco

def render(first=False):
    xml = '<mujoco><worldbody><light pos="0 0 1"/><geom size=".1"/></worldbody></mujoco>'
    model = mujoco.MjModel.from_xml_string(xml)
    try:
        renderer = mujoco.Renderer(model, 64, 64)
    except Exception as exc:
        if not first:
            raise
        print("NO_EGL", exc)
        sys.exit(0)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer.update_scene(data)
    assert renderer.render().max() > 0
    renderer.close()

def torch_ops():
    import aloha_gpa.models  # noqa: F401  (pulls in torch and torchvision)
    import torch
    import torchvision.ops
    from torch.utils._triton import has_triton

    x = torch.nn.functional.conv2d(torch.ones(1, 3, 8, 8), torch.ones(2, 3, 3, 3))
    assert float((x.flatten(1) @ torch.ones(x[0].numel(), 1)).item()) > 0
    boxes = torch.tensor([[0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 1.0, 1.0]])
    assert torchvision.ops.nms(boxes, torch.tensor([1.0, 0.5]), 0.5).tolist() == [0]
    has_triton()  # probes `import triton`; must not crash
"""

_ORDERS = {
    "render_first": "render(first=True)\nimport aloha_gpa\ntorch_ops()\nrender()\n",
    "import_first": "import aloha_gpa\nrender(first=True)\ntorch_ops()\nrender()\n",
}


@pytest.mark.parametrize("order", sorted(_ORDERS))
def test_import_order_with_egl(order: str) -> None:
    """Render, import the package and run torch ops in either order without the process dying."""
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "OMP_NUM_THREADS": "1"}
    code = _PRELUDE + _ORDERS[order] + "print('IMPORT_ORDER_OK')\n"
    result = subprocess.run(
        [sys.executable, "-X", "faulthandler", "-c", code],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if result.returncode == 0 and result.stdout.startswith("NO_EGL"):
        pytest.skip(f"no EGL rendering here: {result.stdout.strip()}")
    assert result.returncode == 0, f"returncode {result.returncode}\n{result.stderr[-3000:]}"
    assert "IMPORT_ORDER_OK" in result.stdout
