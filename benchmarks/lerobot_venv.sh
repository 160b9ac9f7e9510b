#!/usr/bin/env bash
# A second virtual environment with lerobot 0.4.4 beside this project's packages, for
# benchmarks/lerobot_conformance.py. lerobot 0.4.x pins torch<2.11 and rerun-sdk<0.27, so it is
# installed without its dependencies; the project's .venv (torch, gymnasium, aloha_gpa) is added to
# the new environment's path, and only what LeRobot's dataset, env and eval code import is added.
# Video decoding goes through torchcodec, which loads the system's FFmpeg libraries
# (Debian/Ubuntu: `apt-get install ffmpeg`); torchcodec 0.14 is the release built for torch 2.14.
#
#   bash benchmarks/lerobot_venv.sh [VENV]        # default VENV: .venv-lerobot
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${1:-.venv-lerobot}"
PROJECT_PYTHON=.venv/bin/python
TORCHCODEC="${TORCHCODEC:-torchcodec==0.14.0}"

if [ ! -x "$PROJECT_PYTHON" ]; then
    echo "error: $PROJECT_PYTHON is missing; run 'make test' or 'make demo' first" >&2
    exit 1
fi
if ! ldconfig -p | grep -q 'libavcodec\.so\.'; then
    echo "error: no FFmpeg libraries (libavcodec) on this system; torchcodec needs them: apt-get install ffmpeg" >&2
    exit 1
fi
python3 -m venv "$VENV"
SITE=$("$PROJECT_PYTHON" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
NEW_SITE=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
# An executed .pth line: the project's site folder with its own .pth files (the editable aloha_gpa).
echo "import site; site.addsitedir('$(realpath "$SITE")')" > "$NEW_SITE/zz_aloha_gpa_project.pth"
PIP=("$VENV/bin/python" -m pip install --quiet)
"${PIP[@]}" --no-deps lerobot==0.4.4 "accelerate>=1.10,<2" "diffusers>=0.27.2,<0.36"
"${PIP[@]}" "datasets>=4,<5" "huggingface-hub>=0.34.2,<0.36" "av>=15,<16" "$TORCHCODEC" \
    jsonlines draccus==0.10.0 deepdiff termcolor pyserial
"$VENV/bin/python" -c 'import lerobot.scripts.lerobot_eval, torchcodec, aloha_gpa' \
    && echo "ready: $VENV/bin/python -m benchmarks.lerobot_conformance"
