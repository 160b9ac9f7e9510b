"""Every CUDA path of the project in one run of a few minutes, for the first GPU we are lent.

A line per check (pass / fail / skip and why), then ``benchmarks/results/gpu_check.json``
(``gpu_check_cpu.json`` with ``--device cpu``):

1. ``render``: MuJoCo's EGL rendering on this machine's driver, every camera of each suite at its
   default size, ms per frame beside the committed CPU numbers; on CUDA it fails when Mesa's
   software renderer answered instead of the GPU's driver.
2. ``scans``: the selective scan and the SSD on the device against their float64 references,
   values and gradients (``mamba_ssm`` hidden, so this project's own code runs).
3. ``mamba_ssm``: ``pip install mamba-ssm`` where it is missing (skipped with pip's reason where it
   cannot build), then its fused kernels against the same references and against ours.
4. ``training``: a few optimiser steps of ``act``, ``gpa_ram``, ``rvt2`` and ``c2f_ram`` at the
   preset, in fp32 and in bf16 from the same weights and batches: losses finite, the first bf16
   loss within ``BF16_LOSS_TOLERANCE`` of the fp32 one; bf16 steps per second.
5. ``fps``: batch-1 inference of every chunk and keyframe policy at the preset (bf16 where the
   device computes it natively, else fp32), and the ACT chunk against its FLOP floor at the
   device's measured matmul peak.
6. ``ddp``: ``torchrun`` with two NCCL processes trains ``act`` for three steps (two GPUs only).
7. ``evaluation``: ``aloha-gpa eval`` of a smoke ``act`` checkpoint, rendering, one environment
   per core (up to four).

    python -m benchmarks.gpu_check [--device cuda|cpu] [--preset paper|smoke] [--root DIR]
        [--steps 5] [--no-install] [--results DIR]

The script records the few demos it trains on under ``--root`` (a temporary folder by default).
``--device cpu`` hides CUDA and runs every check that does not need it; the tests run it so with
``--preset smoke``, so the script cannot rot before a GPU arrives. Exits 1 when a check fails.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import torch

from aloha_gpa.data.chunk.generate import GenerateConfig, generate
from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes
from aloha_gpa.envs import SUITES, EnvConfig, RenderConfig, load
from aloha_gpa.envs.aloha.constants import ACTION_SIZES, STATE_SIZE
from aloha_gpa.envs.rendering import CameraRig
from aloha_gpa.evaluation.chunk.speed import SpeedSetting, fps_rows
from aloha_gpa.evaluation.keyframe.speed import keyframe_fps_rows
from aloha_gpa.evaluation.timing import matmul_peak
from aloha_gpa.files import write_json
from aloha_gpa.models import POLICY_NAMES, mamba, mamba2
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES
from aloha_gpa.precision import native_bf16
from aloha_gpa.training import (
    make_grasp_config,
    make_keyframe_train_config,
    make_train_config,
    pretrain_grasp,
)
from aloha_gpa.training import train as train_policy
from aloha_gpa.training.config import preset_model, preset_training
from benchmarks.common import RESULTS_DIR, machine, today, trained_step

TRAINED = ("act", "gpa_ram", "rvt2", "c2f_ram")
"""The policies trained by the ``training`` check: both families, with and without GPA and Mamba."""
SCAN_VALUE_TOLERANCE = 1e-4
SCAN_GRADIENT_TOLERANCE = 1e-3
"""Largest error of a scan's outputs / gradients relative to the largest reference value (fp32
against float64; measured errors are ~1e-6)."""
BF16_LOSS_TOLERANCE = 0.05
"""Largest relative difference of the first bf16 training loss from the fp32 one (same weights,
same batch): bf16 keeps 8 bits of mantissa, so single ops are off by ~0.4%."""
RENDER_FRAMES = 10
INSTALL_TIMEOUT_S = 240
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast")


class Skip(Exception):
    """A check that cannot run here; its message says why."""


@dataclass
class Outcome:
    status: str  # "pass", "fail" or "skip"
    summary: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class Context:
    """What the checks share: the device, the preset, and the recordings (made on first use)."""

    device: str
    preset: str
    root: Path
    steps: int
    install: bool
    own_scans: dict[str, dict[str, torch.Tensor]] = field(default_factory=dict)

    @property
    def cuda(self) -> bool:
        return self.device == "cuda"

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(preset_training(self.preset)["input_size"])

    @cached_property
    def aloha_data(self) -> Path:
        """Three scripted transfer-cube demos at the preset's image size."""
        env = EnvConfig(
            "transfer_cube", cameras=("top",), image_size=self.image_size, render=RenderConfig.fast()
        )
        out = self.root / "aloha"
        generate(
            GenerateConfig(env=env, out=out, episodes=3, workers=min(3, os.cpu_count() or 1)),
            show_progress=False,
        )
        return out

    @cached_property
    def panda_data(self) -> Path:
        """A parent folder with two meat_off_grill demos (the suite's cameras; smoke: two at 64 px)."""
        small = {"cameras": ("front", "wrist"), "image_size": (64, 64)} if self.preset == "smoke" else {}
        env = EnvConfig("meat_off_grill", render=RenderConfig.fast(), **small)
        config = KeyframeGenerateConfig(env=env, out=self.root / "panda" / "meat_off_grill", episodes=2)
        generate_keyframes(config, show_progress=False)
        return self.root / "panda"

    @cached_property
    def detector(self) -> Path:
        """The grasp detector of ``gpa_ram``, pretrained for two steps on the ALOHA demos."""
        out = self.root / "grasp"
        pretrain_grasp(
            make_grasp_config(self.aloha_data, out, preset=self.preset, steps=2), show_progress=False
        )
        return out


def committed_cpu_render() -> str:
    """The default look's ms per frame in ``results/render_look.json``, for comparison."""
    path = RESULTS_DIR / "render_look.json"
    if not path.is_file():
        return "no committed CPU render numbers"
    payload = json.loads(path.read_text())
    row = next(row for row in payload["rows"] if "default" in row["look"])
    return f"CPU reference {row['ms_per_frame']:.1f} ms/frame (ALOHA 480x640, {payload['machine']['cpu']})"


def render_rows(suite_name: str, task: str) -> tuple[list[dict[str, Any]], str]:
    """ms per frame and pixel spread of every camera of ``suite_name``; the GL renderer's name."""
    from OpenGL import GL

    suite = SUITES[suite_name]
    env = load(task, cameras=())
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    rows, renderer = [], ""
    for camera in suite.cameras:
        rig = CameraRig(model, (camera,), suite.default_image_size, RenderConfig())
        frame = rig.render(data)[camera]  # creates the GL context and leaves it current
        renderer = GL.glGetString(GL.GL_RENDERER).decode()
        times = []
        for _ in range(RENDER_FRAMES):
            start = time.perf_counter()
            rig.render(data)
            times.append(time.perf_counter() - start)
        rig.close()
        size = "x".join(map(str, suite.default_image_size))
        ms = 1e3 * statistics.median(times)
        rows.append(
            {"suite": suite_name, "camera": camera, "size": size, "ms": ms, "pixel_std": float(frame.std())}
        )
    return rows, renderer


def check_render(ctx: Context) -> Outcome:
    rows, renderers = [], set()
    for suite_name, task in (("aloha", "transfer_cube"), ("panda", "meat_off_grill")):
        suite_rows, renderer = render_rows(suite_name, task)
        rows += suite_rows
        renderers.add(renderer)
    flat = [f"{row['suite']}/{row['camera']}" for row in rows if row["pixel_std"] == 0]
    software = sorted(r for r in renderers if any(name in r.lower() for name in SOFTWARE_RENDERERS))
    timings = ", ".join(f"{row['suite']} {row['camera']} {row['size']} {row['ms']:.1f} ms" for row in rows)
    summary = f"GL renderer {' / '.join(sorted(renderers))}; {timings}; {committed_cpu_render()}"
    data = {"renderers": sorted(renderers), "rows": rows, "cpu_reference": committed_cpu_render()}
    if flat:
        return Outcome("fail", f"blank frames from {flat}; {summary}", data)
    if ctx.cuda and software:
        return Outcome("fail", f"MuJoCo rendered with Mesa's software driver, not the GPU's; {summary}", data)
    return Outcome("pass", summary, data)


def relative_error(value: torch.Tensor, reference: torch.Tensor) -> float:
    """Largest absolute difference over the largest reference magnitude."""
    return float((value.double() - reference.double()).abs().max() / reference.abs().max().clamp_min(1e-30))


def scan_inputs(kind: str, device: str) -> dict[str, torch.Tensor]:
    """Seeded float32 inputs of the selective scan (``"scan"``) or the SSD (``"ssd"``)."""
    generator = torch.Generator().manual_seed(0)

    def randn(*shape: int, scale: float = 1.0) -> torch.Tensor:
        return scale * torch.randn(*shape, generator=generator)

    if kind == "scan":  # a RAM layer's sizes: batch 2, d_inner 64, 300 tokens, d_state 16
        b, d, length, n = 2, 64, 300, 16
        inputs = {
            "u": randn(b, d, length),
            "delta": randn(b, d, length, scale=0.5),
            "A": -randn(d, n).exp(),
            "B": randn(b, n, length),
            "C": randn(b, n, length),
            "D": randn(d),
            "z": randn(b, d, length),
            "delta_bias": randn(d, scale=0.1),
        }
    else:  # Mamba-2: batch 2, 300 tokens, 4 heads of 16, one group, d_state 16
        b, length, h, p, n = 2, 300, 4, 16, 16
        inputs = {
            "x": randn(b, length, h, p),
            "dt": torch.nn.functional.softplus(randn(b, length, h)),
            "A": -randn(h).exp(),
            "B": randn(b, length, 1, n),
            "C": randn(b, length, 1, n),
            "D": randn(h),
        }
    return {name: tensor.to(device).requires_grad_() for name, tensor in inputs.items()}


def scan_outputs(kind: str, inputs: dict[str, torch.Tensor], reference: bool) -> dict[str, torch.Tensor]:
    """Outputs and input gradients (of a fixed random cotangent) of one implementation."""
    if kind == "scan":
        function = mamba.selective_scan_reference if reference else mamba.selective_scan
        outputs = {"y": function(**inputs)}
    else:
        function = mamba2.ssd_reference if reference else mamba2.ssd_chunked
        outputs = dict(zip(("y", "state"), function(**inputs, chunk=32), strict=True))
    generator = torch.Generator().manual_seed(1)
    cotangents = [torch.randn(out.shape, generator=generator).to(out) for out in outputs.values()]
    objective = sum((out * cot).sum() for out, cot in zip(outputs.values(), cotangents, strict=True))
    gradients = torch.autograd.grad(objective, list(inputs.values()))
    return {
        **{k: v.detach() for k, v in outputs.items()},
        **{f"d{k}": g for k, g in zip(inputs, gradients, strict=True)},
    }


def scan_errors(kind: str, device: str) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """Relative errors of each output and gradient against the float64 reference; the outputs."""
    inputs = scan_inputs(kind, device)
    outputs = scan_outputs(kind, inputs, reference=False)
    exact = scan_outputs(
        kind, {k: v.detach().double().requires_grad_() for k, v in inputs.items()}, reference=True
    )
    return {name: relative_error(outputs[name], exact[name]) for name in outputs}, outputs


def scans_within_tolerance(errors: dict[str, dict[str, float]]) -> tuple[bool, str]:
    """Whether every error is within its tolerance; a one-line account of the worst ones."""
    ok, parts = True, []
    for kind, values in errors.items():
        value = max(v for k, v in values.items() if not k.startswith("d"))
        gradient = max(v for k, v in values.items() if k.startswith("d"))
        ok &= value <= SCAN_VALUE_TOLERANCE and gradient <= SCAN_GRADIENT_TOLERANCE
        parts.append(f"{kind}: values {value:.1e}, gradients {gradient:.1e}")
    limits = f"(limits {SCAN_VALUE_TOLERANCE:.0e} / {SCAN_GRADIENT_TOLERANCE:.0e} of the largest value)"
    return ok, f"{'; '.join(parts)} {limits}"


def _clear_kernel_caches() -> None:
    mamba._cuda_selective_scan.cache_clear()
    mamba2._cuda_chunk_scan.cache_clear()


@contextmanager
def mamba_ssm_hidden() -> Iterator[None]:
    """``import mamba_ssm`` fails inside, so the scans dispatch to this project's own code."""
    saved = {name: module for name, module in sys.modules.items() if name.split(".")[0] == "mamba_ssm"}
    for name in saved:
        del sys.modules[name]
    sys.modules["mamba_ssm"] = None  # type: ignore[assignment]
    _clear_kernel_caches()
    try:
        yield
    finally:
        del sys.modules["mamba_ssm"]
        sys.modules.update(saved)
        _clear_kernel_caches()


def check_scans(ctx: Context) -> Outcome:
    errors = {}
    with mamba_ssm_hidden():
        for kind in ("scan", "ssd"):
            errors[kind], ctx.own_scans[kind] = scan_errors(kind, ctx.device)
    ok, summary = scans_within_tolerance(errors)
    return Outcome(
        "pass" if ok else "fail", f"on {ctx.device}, against float64: {summary}", {"errors": errors}
    )


def install_mamba_ssm() -> None:
    """``pip install mamba-ssm`` (it builds against the installed torch); Skip when it cannot."""
    command = [sys.executable, "-m", "pip", "install", "--no-build-isolation", "mamba-ssm"]
    try:
        result = subprocess.run(command, capture_output=True, text=True, timeout=INSTALL_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise Skip(f"pip install mamba-ssm did not finish within {INSTALL_TIMEOUT_S} s") from None
    if result.returncode != 0:
        lines = [line for line in (result.stderr + result.stdout).splitlines() if line.strip()]
        raise Skip(f"pip install mamba-ssm failed: {lines[-1].strip() if lines else 'no output'}")
    importlib.invalidate_caches()


def check_mamba_ssm(ctx: Context) -> Outcome:
    if not ctx.cuda:
        raise Skip("its fused kernels are CUDA-only")
    if importlib.util.find_spec("mamba_ssm") is None:
        if not ctx.install:
            raise Skip("mamba_ssm is not installed (--no-install)")
        install_mamba_ssm()
    _clear_kernel_caches()
    if mamba._cuda_selective_scan() is None:
        raise Skip("mamba_ssm imports, but its selective-scan CUDA extension does not load")
    kinds = ["scan", "ssd"] if mamba2._cuda_chunk_scan() is not None else ["scan"]
    errors, from_ours = {}, {}
    for kind in kinds:
        errors[kind], fused = scan_errors(kind, ctx.device)
        if kind in ctx.own_scans:
            from_ours[kind] = max(relative_error(fused[n], ctx.own_scans[kind][n]) for n in fused)
    ok, summary = scans_within_tolerance(errors)
    versus = ", ".join(f"{k} {v:.1e}" for k, v in from_ours.items()) or "not measured (no scans check)"
    missing = "" if "ssd" in errors else "; SSD: the Triton kernel does not import"
    return Outcome(
        "pass" if ok else "fail",
        f"fused kernels against float64: {summary}; largest difference from ours: {versus}{missing}",
        {"errors": errors, "differences_from_ours": from_ours},
    )


def train_config(ctx: Context, policy: str, bf16: bool, out: Path):
    """``policy`` at the preset for ``ctx.steps`` steps, every step logged, one validation at the end."""
    settings = {
        "steps": ctx.steps,
        "log_every": 1,
        "val_every": ctx.steps,
        "checkpoint_every": ctx.steps,
        "val_batches": 1,
        "bf16": bf16,
    }
    if policy in KEYFRAME_POLICY_NAMES:
        return make_keyframe_train_config(policy, [ctx.panda_data], out, preset=ctx.preset, **settings)
    grasp = str(ctx.detector) if policy.startswith("gpa_") else None
    return make_train_config(
        policy, str(ctx.aloha_data), str(out), preset=ctx.preset, grasp_checkpoint=grasp, **settings
    )


def train_losses(ctx: Context, policy: str, precision: str) -> tuple[list[float], list[float]]:
    """The loss and the elapsed seconds of every step of one short run."""
    out = ctx.root / "train" / f"{policy}_{precision}"
    train_policy(train_config(ctx, policy, precision == "bf16", out), show_progress=False)
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    steps = [record for record in records if "loss" in record]
    return [record["loss"] for record in steps], [record["time_s"] for record in steps]


def training_row(ctx: Context, policy: str) -> dict[str, Any]:
    fp32, _ = train_losses(ctx, policy, "fp32")
    bf16, seconds = train_losses(ctx, policy, "bf16")
    differences = [abs(b - f) / max(abs(f), 1e-12) for b, f in zip(bf16, fp32, strict=True)]
    per_step = (seconds[-1] - seconds[0]) / max(1, len(seconds) - 1)  # the first step warms up
    return {
        "policy": policy,
        "fp32_losses": fp32,
        "bf16_losses": bf16,
        "first_difference": differences[0],
        "largest_difference": max(differences),
        "finite": all(map(math.isfinite, fp32 + bf16)),
        "bf16_steps_per_s": 1.0 / per_step if per_step > 0 else None,
    }


def check_training(ctx: Context) -> Outcome:
    rows = [training_row(ctx, policy) for policy in TRAINED]
    bad = [
        row["policy"] for row in rows if not row["finite"] or row["first_difference"] > BF16_LOSS_TOLERANCE
    ]
    parts = [
        f"{row['policy']} loss {row['fp32_losses'][0]:.3f} fp32 / {row['bf16_losses'][0]:.3f} bf16 "
        f"({row['first_difference']:.1%}, at most {row['largest_difference']:.1%} over {ctx.steps} steps), "
        f"{row['bf16_steps_per_s'] or float('nan'):.2f} bf16 steps/s"
        for row in rows
    ]
    summary = f"{ctx.preset} preset on {ctx.device}: " + "; ".join(parts)
    if bad:
        return Outcome(
            "fail",
            f"non-finite or bf16 beyond {BF16_LOSS_TOLERANCE:.0%} of fp32: {bad}; {summary}",
            {"rows": rows},
        )
    return Outcome("pass", summary, {"rows": rows})


def flop_rate(flops: float) -> str:
    return f"{flops / 1e12:.1f} TFLOP/s" if flops >= 1e12 else f"{flops / 1e9:.0f} GFLOP/s"


def check_fps(ctx: Context) -> Outcome:
    precision = "bf16" if native_bf16(ctx.device) else "fp32"
    act = preset_model(ctx.preset, ("top",), STATE_SIZE, ACTION_SIZES["joint"])
    setting = SpeedSetting((1,), ctx.image_size, act, "mamba", 10, ctx.device)
    chunk = fps_rows(POLICY_NAMES, setting, [precision], show=False)
    keyframe = keyframe_fps_rows(
        KEYFRAME_POLICY_NAMES, presets=[ctx.preset], precisions=[precision], device=ctx.device, show=False
    )
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    peak = matmul_peak(dtype, size=8192 if ctx.cuda else 2048, device=ctx.device)
    act_row = next(row for row in chunk if row["policy"] == "act")
    floor_ms = 1e3 * act_row["gflop_per_chunk"] * 1e9 / peak
    rows = chunk + keyframe
    timings = ", ".join(f"{row['policy']} {row['median_ms']:.1f} ms" for row in rows)
    summary = (
        f"{ctx.preset} preset, {precision}, batch 1: {timings}; act's chunk {act_row['median_ms']:.1f} ms "
        f"against its floor {floor_ms:.2f} ms ({act_row['gflop_per_chunk']:.1f} GFLOP at "
        f"{flop_rate(peak)}, {floor_ms / act_row['median_ms']:.0%} of peak)"
    )
    finite = all(math.isfinite(row["median_ms"]) and row["median_ms"] > 0 for row in rows)
    data = {"precision": precision, "matmul_peak_tflops": peak / 1e12, "act_floor_ms": floor_ms, "rows": rows}
    return Outcome("pass" if finite else "fail", summary, data)


def check_ddp(ctx: Context) -> Outcome:
    if not ctx.cuda:
        raise Skip("NCCL needs CUDA devices (DDP on the CPU, gloo: tests/training/test_distributed.py)")
    if torch.cuda.device_count() < 2:
        raise Skip(f"needs two GPUs; this machine has {torch.cuda.device_count()}")
    out = ctx.root / "ddp"
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "aloha_gpa.cli",
        "train",
        "--policy",
        "act",
        "--data",
        str(ctx.aloha_data),
        "--preset",
        ctx.preset,
        "--steps",
        "3",
        "--out",
        str(out),
    ]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0 or trained_step(out) != 3:
        tail = (result.stderr.strip().splitlines() or ["no output"])[-1]
        return Outcome("fail", f"torchrun exited {result.returncode}, step {trained_step(out)}: {tail}")
    return Outcome("pass", "two NCCL processes trained act for 3 steps; rank 0 saved the checkpoint")


def check_evaluation(ctx: Context) -> Outcome:
    run = ctx.root / "eval_run"
    train_policy(
        make_train_config("act", str(ctx.aloha_data), str(run), preset="smoke", steps=4), show_progress=False
    )
    envs = min(4, os.cpu_count() or 1) if ctx.cuda else 1
    out = ctx.root / "eval"
    command = [
        sys.executable,
        "-m",
        "aloha_gpa.cli",
        "eval",
        "--checkpoint",
        str(run),
        "--episodes",
        str(envs),
        "--envs",
        str(envs),
        "--out",
        str(out),
    ]
    start = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if result.returncode != 0:
        return Outcome(
            "fail", f"aloha-gpa eval exited {result.returncode}: {result.stderr.strip().splitlines()[-1:]}"
        )
    summary = json.loads((out / "eval_info.json").read_text())["summary"]
    data = {"episodes": envs, "envs": envs, "seconds": seconds, "success_rate": summary["success"]["rate"]}
    size = "x".join(map(str, ctx.image_size))
    return Outcome(
        "pass",
        f"{envs} episode(s) of transfer_cube at {size} with {envs} env(s) in {seconds:.0f} s "
        f"(the command, start to end; success {summary['success']['rate']:.0%} of an untrained act)",
        data,
    )


CHECKS: dict[str, Callable[[Context], Outcome]] = {
    "render": check_render,
    "scans": check_scans,
    "mamba_ssm": check_mamba_ssm,
    "training": check_training,
    "fps": check_fps,
    "ddp": check_ddp,
    "evaluation": check_evaluation,
}


def run_check(name: str, ctx: Context) -> dict[str, Any]:
    """One check as a result row; an exception is a failure with its last line, not the end of the run."""
    start = time.perf_counter()
    try:
        outcome = CHECKS[name](ctx)
    except Skip as reason:
        outcome = Outcome("skip", str(reason))
    except Exception as error:  # a broken path must not hide the checks after it
        where = traceback.extract_tb(error.__traceback__)[-1]
        outcome = Outcome(
            "fail", f"{type(error).__name__}: {error} ({Path(where.filename).name}:{where.lineno})"
        )
    row = {
        "check": name,
        "status": outcome.status,
        "summary": outcome.summary,
        "seconds": time.perf_counter() - start,
        "data": outcome.data,
    }
    print(f"{outcome.status.upper():4} {name:<10} {outcome.summary} [{row['seconds']:.0f} s]", flush=True)
    return row


def device_description(device: str) -> str:
    if device == "cuda":
        properties = torch.cuda.get_device_properties(0)
        memory = properties.total_memory / 2**30
        return (
            f"{torch.cuda.device_count()} x {properties.name} ({memory:.0f} GiB), CUDA {torch.version.cuda}"
        )
    return f"CPU ({machine()['cpu']}, {os.cpu_count()} cores)"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--device", choices=("cuda", "cpu"), default="cuda", help="cpu: the dry run (CUDA hidden)"
    )
    parser.add_argument(
        "--preset", choices=("paper", "smoke"), default="paper", help="model sizes (default: paper)"
    )
    parser.add_argument("--root", type=Path, help="folder for the demos and runs (default: a temporary one)")
    parser.add_argument("--steps", type=int, default=5, help="optimiser steps per training run (default: 5)")
    parser.add_argument(
        "--no-install", dest="install", action="store_false", help="do not pip install mamba-ssm"
    )
    parser.add_argument(
        "--checks", nargs="+", choices=list(CHECKS), default=list(CHECKS), help="checks to run"
    )
    parser.add_argument(
        "--results", type=Path, default=RESULTS_DIR, help="folder of the JSON (default: results/)"
    )
    args = parser.parse_args(argv)
    if args.device == "cpu":
        os.environ["CUDA_VISIBLE_DEVICES"] = ""
    elif not torch.cuda.is_available():
        sys.exit("error: --device cuda: no CUDA device here; --device cpu runs the dry run")
    with tempfile.TemporaryDirectory(prefix="gpu_check_") as scratch:
        ctx = Context(args.device, args.preset, args.root or Path(scratch), args.steps, args.install)
        print(
            f"gpu_check on {device_description(args.device)}, torch {torch.__version__}, {args.preset} preset"
        )
        rows = [run_check(name, ctx) for name in args.checks]
    payload = {
        "date": today(),
        "machine": machine(),
        "device": device_description(args.device),
        "torch": torch.__version__,
        "preset": args.preset,
        "steps": args.steps,
        "checks": rows,
    }
    name = "gpu_check" if args.device == "cuda" else "gpu_check_cpu"
    args.results.mkdir(parents=True, exist_ok=True)
    write_json(args.results / f"{name}.json", payload)
    return payload


if __name__ == "__main__":
    results = main()
    sys.exit(1 if any(row["status"] == "fail" for row in results["checks"]) else 0)
