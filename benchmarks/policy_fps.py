"""Policy inference speed, side by side in one process: ``select_action`` latency with a fresh
chunk per call, encoder-only latency against token count, and FLOPs against the matmul peak.

1. The four policies (plus ``ram`` / ``gpa_ram`` with the Mamba-2 mixer) at the ALOHA setting:
   paper-size ACT (d 512, 8 heads, FFN 3200, 4 encoder layers, k = 100; RAM 4 layers), 480x640
   images, one camera and four, fp32 and bf16 autocast, batch 1.
2. Encoder only (4 layers, d 512): ACT's transformer encoder vs RAM (Mamba, Mamba-2) on 300 to
   9600 image tokens (1 to 32 views of 300) plus the 2 prefix tokens, under bf16 with the cached
   bf16 weights the policies infer with; at each token count and precision the three encoders
   are timed in turns, and the plot's log-log axes show the slopes
   (attention's quadratic term against the scans' linear one) and where they cross.
3. This machine's measured matmul peak (2048^3, fp32 and bf16) and each policy's achieved rate.
4. The four policies eager against compiled (``InferenceConfig(compile=True)``: torch.compile with
   frozen weights), bf16, the same weights timed in turns, with the compile time.

Prints tables; writes ``benchmarks/results/policy_fps.json`` and ``policy_fps.png``. ``--sections``
measures only some sections and keeps the others of the existing JSON (each section records
when it was measured). The keyframe policies' latency is the keyframe comparison's
(``keyframe_compare.py --stage fps``), beside their success rates.

    python -m benchmarks.policy_fps [--iterations 10] [--threads 2] [--n-cameras 1 4]
        [--tokens 300 600 1200 2400 4800 9600] [--sections policies encoders compiled]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from aloha_gpa.evaluation.chunk.speed import (
    SpeedSetting,
    benchmark_policy,
    chunk_flops,
    compiled_rows,
    fps_rows,
    random_observation,
)
from aloha_gpa.evaluation.timing import Latency, interleaved_latencies, matmul_peak
from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.models.bf16_weights import Bf16Weights
from aloha_gpa.models.ram import RAMEncoder
from aloha_gpa.models.transformer import TransformerEncoder
from benchmarks.common import RESULTS_DIR, machine, write_result

D_MODEL, LAYERS, HEADS, FFN, TOKENS_PER_VIEW = 512, 4, 8, 3200, 300


ENCODERS = ("transformer", "ram_mamba", "ram_mamba2")


def build_encoder(kind: str, tokens: int) -> torch.nn.Module:
    """One of :data:`ENCODERS` for 2 prefix tokens + ``tokens`` image tokens (views of 300)."""
    torch.manual_seed(0)
    if kind == "transformer":
        return TransformerEncoder(LAYERS, D_MODEL, HEADS, FFN, 0.1).eval()
    return RAMEncoder(
        D_MODEL, n_views=tokens // TOKENS_PER_VIEW, n_layers=LAYERS, n_heads=HEADS,
        dim_feedforward=FFN, mixer=kind.removeprefix("ram_"),
    ).eval()  # fmt: skip


def encoder_latencies(tokens: int, bf16: bool, iterations: int) -> dict[str, Latency]:
    """Latency of each of :data:`ENCODERS` on ``tokens`` image tokens, timed in turns."""
    x = torch.randn(1, 2 + tokens, D_MODEL)
    pos = torch.randn(2 + tokens, D_MODEL)

    def call_of(encoder: torch.nn.Module):
        weights = Bf16Weights(encoder)  # as the policies infer: bf16 weights cast once, not per call

        def call() -> None:
            with torch.inference_mode(), weights.autocast("cpu", enabled=bf16):
                encoder(x, pos)

        return call

    calls = {kind: call_of(build_encoder(kind, tokens)) for kind in ENCODERS}
    return interleaved_latencies(calls, iterations)


def _grouped_bars(axis, rows: list[dict], group_of, title: str, xlabel: str) -> None:
    """One group per ``group_of(row)`` (in first-seen order), one bar per precision, a legend."""
    groups = list(dict.fromkeys(group_of(r) for r in rows))
    precisions = list(dict.fromkeys(r["precision"] for r in rows))
    width = 0.8 / len(precisions)
    for index, precision in enumerate(precisions):
        values = {group_of(r): r["median_ms"] for r in rows if r["precision"] == precision}
        positions = [g + (index - (len(precisions) - 1) / 2) * width for g in range(len(groups))]
        axis.bar(positions, [values.get(group, 0.0) for group in groups], width, label=precision)
    axis.set_xticks(range(len(groups)), groups, rotation=45, ha="right", fontsize=8)
    axis.set(ylabel="median ms (batch 1)", xlabel=xlabel, title=title)
    axis.grid(alpha=0.3, axis="y")
    axis.legend(fontsize=8)


def plot(
    policy_rows: list[dict],
    encoder_rows: list[dict],
    path,
    compiled: list[dict] | None = None,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    left = axes[0]
    for index, kind in enumerate(sorted({r["encoder"] for r in encoder_rows})):
        for precision, style in (("fp32", "-o"), ("bf16", "--s")):
            points = [
                (r["tokens"], r["median_ms"])
                for r in encoder_rows
                if (r["encoder"], r["precision"]) == (kind, precision)
            ]
            left.plot(*zip(*points, strict=True), style, color=f"C{index}", label=f"{kind} {precision}")
    left.set(xlabel="image tokens", ylabel="median ms (batch 1)", title="encoder only, 4 layers, d 512")
    left.set(xscale="log", yscale="log")
    left.grid(alpha=0.3, which="both")
    left.legend(fontsize=8)
    compiled_bars = [
        {**r, "precision": f"{r['precision']} compiled", "median_ms": r["compiled_ms"]}
        for r in compiled or []
    ]
    _grouped_bars(axes[1], policy_rows + compiled_bars, lambda r: f"{r['policy']}, {r['cameras']} cam",
                  "select_action with a fresh chunk, 480x640", "policy, cameras")  # fmt: skip
    figure.tight_layout()
    figure.savefig(path, dpi=110)


def policy_latency_rows(args: argparse.Namespace, peaks: dict[str, float]) -> list[dict]:
    """``select_action`` latency of every policy (and the Mamba-2 RAMs), with FLOP rates."""
    policy_rows = []
    for mixer, names in (("mamba", POLICY_NAMES), ("mamba2", ("ram", "gpa_ram"))):
        setting = SpeedSetting(cameras=args.n_cameras, ram_mixer=mixer, iterations=args.iterations)
        rows = fps_rows(names, setting, show=False)
        for row in rows:
            if mixer != "mamba":
                row["policy"] = f"{row['policy']}[{mixer}]"
            achieved = row["gflop_per_chunk"] * 1e9 / (row["median_ms"] / 1e3)
            row["achieved_gflops"] = achieved / 1e9
            row["fraction_of_peak"] = achieved / peaks[row["precision"]]
            print(
                f"{row['policy']:<16} cams {row['cameras']} {row['precision']}  "
                f"median {row['median_ms']:8.1f} ms  "
                f"p95 {row['p95_ms']:8.1f} ms  {row['fps']:6.2f} FPS  {row['gflop_per_chunk']:6.1f} GFLOP  "
                f"{row['achieved_gflops']:6.0f} GFLOP/s ({row['fraction_of_peak']:.0%} of peak)",
                flush=True,
            )
        policy_rows += rows
    policy_rows.sort(key=lambda r: (r["cameras"], r["precision"] != "fp32", r["policy"]))
    return policy_rows


def encoder_sweep(token_counts: list[int], iterations: int) -> list[dict]:
    """Encoder-only rows: each token count and precision, the encoders timed in turns."""
    rows = []
    for tokens in token_counts:
        for precision in ("fp32", "bf16"):
            latencies = encoder_latencies(tokens, precision == "bf16", iterations)
            for kind, latency in latencies.items():
                rows.append(
                    {
                        "encoder": kind,
                        "tokens": tokens,
                        "precision": precision,
                        "median_ms": 1e3 * latency.median_s,
                    }
                )
            print(
                f"encoder {tokens:>5} tokens {precision}  "
                + "  ".join(
                    f"{kind} {1e3 * latency.median_s:8.1f} ms" for kind, latency in latencies.items()
                ),
                flush=True,
            )
    return rows


SECTIONS = ("policies", "encoders", "compiled")


def compiled_section(args: argparse.Namespace, peaks: dict[str, float]) -> list[dict]:
    """Eager against compiled bf16 chunks of the four policies, with the compiled rate of peak."""
    rows = compiled_rows(POLICY_NAMES, SpeedSetting(cameras=args.n_cameras, iterations=args.iterations))
    for row in rows:
        policy = benchmark_policy(row["policy"], n_cameras=row["cameras"], bf16=True)
        gflop = chunk_flops(policy, random_observation(row["cameras"], (480, 640))) / 1e9
        row["gflop_per_chunk"] = gflop
        row["compiled_fraction_of_peak"] = gflop * 1e9 / (row["compiled_ms"] / 1e3) / peaks["bf16"]
        fraction = row["compiled_fraction_of_peak"]
        print(f"  {row['policy']} {row['cameras']} cam compiled: {fraction:.0%} of peak")
    return rows


def measure(section: str, args: argparse.Namespace, peaks: dict[str, float]) -> list[dict]:
    if section == "policies":
        return policy_latency_rows(args, peaks)
    if section == "encoders":
        return encoder_sweep(args.tokens, max(3, args.iterations // 2))
    return compiled_section(args, peaks)


def draw(payload: dict) -> None:
    plot(
        payload["policies"],
        payload["encoders"],
        RESULTS_DIR / "policy_fps.png",
        payload.get("compiled"),
    )
    print(f"wrote {RESULTS_DIR / 'policy_fps.png'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--n-cameras", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--tokens", type=int, nargs="+", default=[300, 600, 1200, 2400, 4800, 9600])
    parser.add_argument(
        "--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
        help="measure only these; the others are kept from the existing policy_fps.json",
    )  # fmt: skip
    parser.add_argument(
        "--plot-only",
        action="store_true",
        help="redraw policy_fps.png from policy_fps.json, measuring nothing",
    )
    args = parser.parse_args()
    path = RESULTS_DIR / "policy_fps.json"
    if args.plot_only:
        draw(json.loads(path.read_text()))
        return
    torch.set_num_threads(args.threads)
    kept = {}
    if set(args.sections) != set(SECTIONS):
        if not path.is_file():
            raise SystemExit(f"--sections: {path} does not exist yet; measure all sections first")
        kept = json.loads(path.read_text())

    peaks = {"fp32": matmul_peak(torch.float32), "bf16": matmul_peak(torch.bfloat16)}
    print(
        f"matmul peak (2048^3): fp32 {peaks['fp32'] / 1e9:.0f} GFLOP/s, "
        f"bf16 {peaks['bf16'] / 1e9:.0f} GFLOP/s"
    )
    info = machine()
    payload = {**kept, "machine": info, "threads": args.threads}
    payload["matmul_peak_gflops"] = {k: v / 1e9 for k, v in peaks.items()}
    measured = dict(kept.get("measured", {}))
    for section in args.sections:
        payload[section] = measure(section, args, peaks)
        measured[section] = {"date": time.strftime("%Y-%m-%d"), "cpu": info["cpu"], "threads": args.threads}
    payload["measured"] = measured
    print(f"machine: {info['cpu']}, {info['cores']} cores, {args.threads} torch threads, batch 1")
    print(f"wrote {write_result('policy_fps', payload)}")
    draw(payload)


if __name__ == "__main__":
    main()
