"""``aloha-gpa export-lerobot`` against its targets: time, size and memory.

Records ``--episodes`` (50) scripted transfer-cube demos with one camera at 480x640 (the default
recording; resumed if the folder is there), exports the first 10 and all of them, each in a fresh
process, and reports per export the wall time against the recording's (the seconds the manifest
says those episodes took), the output's size against the exported HDF5 files', and the peak
resident memory of the exporter and of its ffmpeg encoder. Targets: export time <= recording time,
size <= a third of the HDF5's, memory flat in the episode count.

    python -m benchmarks.lerobot_export --root RUNS [--episodes 50]

Writes ``benchmarks/results/lerobot_export.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

from aloha_gpa.data.chunk.generate import GenerateConfig, generate
from aloha_gpa.data.chunk.recordings import episode_files
from aloha_gpa.data.folders import MANIFEST
from aloha_gpa.envs import EnvConfig
from benchmarks.common import machine, run_main, write_result

EXPORT_PROCESS = """
import json, resource, sys, time
from aloha_gpa.data.lerobot.export import export_lerobot
start = time.perf_counter()
export_lerobot(sys.argv[1], sys.argv[2], show_progress=False)
seconds = time.perf_counter() - start
peak = {who: resource.getrusage(code).ru_maxrss / 1024
        for who, code in (("exporter", resource.RUSAGE_SELF), ("ffmpeg", resource.RUSAGE_CHILDREN))}
print(json.dumps({"seconds": seconds, "peak_rss_mb": peak}))
"""
"""One export in a fresh process, so that its peak memory is its own (ru_maxrss in KiB)."""


def folder_mb(folder: Path) -> float:
    return sum(path.stat().st_size for path in folder.rglob("*") if path.is_file()) / 2**20


def record(out: Path, episodes: int) -> list[float]:
    """The demos (resumed when ``out`` has some); the seconds each episode took to record."""
    if len(list(out.glob("episode_*.hdf5"))) < episodes or not (out / MANIFEST).is_file():
        config = GenerateConfig(env=EnvConfig("transfer_cube", cameras=("top",)), out=out, episodes=episodes)
        generate(config, show_progress=True)
    return [float(episode["seconds"]) for episode in json.loads((out / MANIFEST).read_text())["episodes"]]


def first_episodes(data: Path, count: int, out: Path) -> Path:
    """A recording folder of the first ``count`` episodes of ``data`` (links, same manifest)."""
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for path in episode_files(data)[:count]:
        (out / path.name).symlink_to(path.resolve())
    shutil.copy(data / MANIFEST, out / MANIFEST)
    return out


def export(data: Path, out: Path) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    result = subprocess.run(
        [sys.executable, "-c", EXPORT_PROCESS, str(data), str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        sys.exit(f"error: export of {data} failed: {result.stderr.strip().splitlines()[-1]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="folder for the demos and the exports")
    parser.add_argument("--episodes", type=int, default=50, help="demos recorded and exported (default: 50)")
    args = parser.parse_args(argv)
    data = args.root / "transfer_cube_480x640"
    recording_s = record(data, args.episodes)[: args.episodes]
    rows = []
    for count in sorted({min(10, args.episodes), args.episodes}):
        source = data if count == args.episodes else first_episodes(data, count, args.root / f"first_{count}")
        out = args.root / f"lerobot_{count}"
        measured = export(source, out)
        source_mb = sum(path.stat().st_size for path in episode_files(data)[:count]) / 2**20
        row = {
            "episodes": count,
            "export_s": measured["seconds"],
            "recording_s": sum(recording_s[:count]),
            "hdf5_mb": source_mb,
            "export_mb": folder_mb(out),
            "peak_rss_mb": measured["peak_rss_mb"],
        }
        rows.append(row)
        print(
            f"{count:3d} episodes: export {row['export_s']:.0f} s (recording {row['recording_s']:.0f} s, "
            f"ratio {row['export_s'] / row['recording_s']:.2f}); {row['export_mb']:.1f} MB of "
            f"{source_mb:.1f} MB HDF5 ({row['export_mb'] / source_mb:.3f}); peak memory exporter "
            f"{row['peak_rss_mb']['exporter']:.0f} MB, ffmpeg {row['peak_rss_mb']['ffmpeg']:.0f} MB",
            flush=True,
        )
    write_result(
        "lerobot_export",
        {
            "machine": machine(),
            "setting": "transfer_cube 50 Hz, camera top at 480x640, lzf HDF5, default render",
            "rows": rows,
        },
    )


if __name__ == "__main__":
    run_main(main)
