"""``benchmarks/common.py``: what every results row says about the machine it was measured on, and how
jobs share the cores."""

from pathlib import Path

from benchmarks import common


def test_the_machine_names_its_arithmetic(monkeypatch, tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("model name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 avx512f avx512_bf16\n")
    real = Path

    def fake_path(name, *rest):
        return cpuinfo if name == "/proc/cpuinfo" else real(name, *rest)

    monkeypatch.setattr(common, "Path", fake_path)
    assert common.machine()["cpu"] == "AMD EPYC" and common.machine()["simd"] == "avx512_bf16"
    cpuinfo.write_text("model name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2\n")
    assert common.machine()["simd"] == "avx2"  # the other EPYC: bf16 emulated


def test_jobs_share_the_cores_among_the_items_that_run_at_once(monkeypatch):
    monkeypatch.setattr(common.os, "cpu_count", lambda: 4)
    shares = {}
    common.in_parallel(lambda item, threads: shares.setdefault(item, threads), ["only"], jobs=2)
    common.in_parallel(lambda item, threads: shares.setdefault(item, threads), ["a", "b", "c"], jobs=2)
    assert shares == {"only": 4, "a": 2, "b": 2, "c": 2}
