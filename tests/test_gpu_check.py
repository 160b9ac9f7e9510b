"""``benchmarks/gpu_check.py``: its CPU dry run passes every check that does not need CUDA and says
why it skips the others; a broken or software-rendered path is reported as a failure."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import gpu_check
from aloha_gpa.models import mamba, mamba2

EXPECTED = {
    "render": "pass",
    "scans": "pass",
    "mamba_ssm": "skip",
    "training": "pass",
    "fps": "pass",
    "ddp": "skip",
    "evaluation": "pass",
}


def test_cpu_dry_run_with_the_smoke_preset(tmp_path, monkeypatch):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")  # restored after the test (main sets it)
    argv = ["--device", "cpu", "--preset", "smoke", "--steps", "2", "--root", str(tmp_path / "runs")]
    payload = gpu_check.main([*argv, "--results", str(tmp_path)])
    rows = {row["check"]: row for row in payload["checks"]}
    assert {name: row["status"] for name, row in rows.items()} == EXPECTED, payload["checks"]
    assert "CUDA-only" in rows["mamba_ssm"]["summary"] and "NCCL" in rows["ddp"]["summary"]
    training = rows["training"]["data"]["rows"]
    assert [row["policy"] for row in training] == list(gpu_check.TRAINED)
    assert all(len(row["fp32_losses"]) == len(row["bf16_losses"]) == 2 and row["finite"] for row in training)
    fps = rows["fps"]["data"]
    assert {row["policy"] for row in fps["rows"]} >= {"act", "gpa_ram", "rvt2", "gpa_c2f_ram"}
    assert fps["act_floor_ms"] > 0 and fps["matmul_peak_tflops"] > 0
    cameras = {(row["suite"], row["camera"]) for row in rows["render"]["data"]["rows"]}
    assert ("aloha", "top") in cameras and ("panda", "wrist") in cameras
    assert json.loads((tmp_path / "gpu_check_cpu.json").read_text())["checks"] == payload["checks"]


def test_a_check_that_raises_is_a_one_line_failure(monkeypatch, capsys):
    def broken(ctx):
        raise RuntimeError("CUDA error: no kernel image is available")

    monkeypatch.setitem(gpu_check.CHECKS, "scans", broken)
    row = gpu_check.run_check("scans", ctx=None)
    assert row["status"] == "fail"
    assert row["summary"].startswith("RuntimeError: CUDA error: no kernel image")
    assert capsys.readouterr().out.startswith("FAIL scans")


def test_software_rendering_fails_on_cuda(monkeypatch, tmp_path):
    rows = [{"suite": "aloha", "camera": "top", "size": "480x640", "ms": 60.0, "pixel_std": 30.0}]
    monkeypatch.setattr(gpu_check, "render_rows", lambda suite, task: (rows, "llvmpipe (LLVM 15.0.6)"))
    context = gpu_check.Context("cuda", "smoke", tmp_path, 2, install=False)
    outcome = gpu_check.check_render(context)
    assert outcome.status == "fail" and "software driver" in outcome.summary
    assert (
        gpu_check.check_render(gpu_check.Context("cpu", "smoke", tmp_path, 2, install=False)).status == "pass"
    )


def test_errors_beyond_the_tolerances_fail():
    ok, _ = gpu_check.scans_within_tolerance({"scan": {"y": 1e-6, "du": 1e-5}})
    assert ok
    ok, summary = gpu_check.scans_within_tolerance({"scan": {"y": 1e-6, "du": 5e-3}})
    assert not ok and "gradients 5.0e-03" in summary


def test_mamba_ssm_hidden_blocks_the_fused_kernels_and_restores(monkeypatch):
    fake = type(sys)("mamba_ssm")
    monkeypatch.setitem(sys.modules, "mamba_ssm", fake)
    with gpu_check.mamba_ssm_hidden():
        with pytest.raises(ImportError):
            import mamba_ssm  # noqa: F401
        assert mamba._cuda_selective_scan() is None and mamba2._cuda_chunk_scan() is None
    assert sys.modules["mamba_ssm"] is fake
