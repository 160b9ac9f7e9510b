"""``benchmarks/gpu_check.py``: its CPU dry run passes every check that does not need CUDA and says
why it skips the others; a broken or software-rendered path is reported as a failure."""

import json
import sys

import pytest
from benchmarks import gpu_check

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


def test_fused_kernels_are_compared_with_the_references_and_ours(monkeypatch, tmp_path):
    """The mamba_ssm check's bookkeeping, on the CPU: "fused" kernels that are our own code must
    match the float64 references and differ from ours by nothing."""
    context = gpu_check.Context("cpu", "smoke", tmp_path, 2, install=False)
    errors, context.own_scans["scan"] = gpu_check.scan_errors("scan", "cpu")
    monkeypatch.setattr(gpu_check.importlib.util, "find_spec", lambda name: object())
    monkeypatch.setattr(gpu_check, "_clear_kernel_caches", lambda: None)
    monkeypatch.setattr(mamba, "_cuda_selective_scan", lambda: object())
    monkeypatch.setattr(mamba2, "_cuda_chunk_scan", lambda: None)
    monkeypatch.setattr(gpu_check.Context, "cuda", property(lambda self: True))  # CUDA's path, CPU tensors
    outcome = gpu_check.check_mamba_ssm(context)
    assert outcome.status == "pass", outcome.summary
    assert outcome.data["errors"]["scan"] == errors and outcome.data["differences_from_ours"] == {"scan": 0.0}
    assert "SSD: the Triton kernel does not import" in outcome.summary
