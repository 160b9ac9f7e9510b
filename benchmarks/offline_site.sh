#!/usr/bin/env bash
# The packages this project needs on a CUDA machine that has no network access but an image with
# PyTorch, torchvision, NumPy, SciPy, h5py, einops, safetensors, tqdm, matplotlib, pyarrow, Pillow,
# imageio, absl-py, protobuf, lxml and requests already in it: MuJoCo, dm_control, gymnasium,
# gym-aloha's scene and gymnasium-robotics' Panda meshes, as one xz-compressed site folder (~30 MB)
# to copy there. Assets nothing here loads are left out (dm_control's locomotion and dog models,
# gymnasium-robotics' hands and kitchen), so the archive stays small enough to travel with the tree.
#
#   bash benchmarks/offline_site.sh [OUT] [PYTHON_VERSION]   # defaults: .offline/site.tar.xz, 3.12
#
# On the machine, from the repository root:
#   mkdir -p /tmp/site && tar -xJf .offline/site.tar.xz -C /tmp/site
#   export PYTHONPATH=/tmp/site:$PWD/src && python3 -m benchmarks.gpu_check
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-.offline/site.tar.xz}"
PYTHON_VERSION="${2:-3.12}"
STAGE=$(mktemp -d)
trap 'rm -rf "$STAGE"' EXIT

PLATFORMS=()
for platform in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64; do
    PLATFORMS+=(--platform "$platform")
done
python3 -m pip install --quiet --target "$STAGE/site" --no-deps --only-binary=:all: \
    --python-version "$PYTHON_VERSION" --implementation cp "${PLATFORMS[@]}" \
    mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 dm-control==1.0.52 dm-env dm-tree labmaze \
    glfw pyopengl "gymnasium>=1.2" farama-notifications cloudpickle gym-aloha==0.1.3 "gymnasium-robotics>=1.4"

SITE="$STAGE/site"
rm -rf "$SITE"/dm_control/locomotion "$SITE"/dm_control/suite/dog_assets "$SITE"/dm_control/blender \
    "$SITE"/dm_control/suite/all_domains.png "$SITE"/bin
ASSETS="$SITE/gymnasium_robotics/envs/assets"
find "$ASSETS" -mindepth 1 -maxdepth 1 ! -name kitchen_franka -exec rm -rf {} +
find "$ASSETS/kitchen_franka" -mindepth 1 -maxdepth 1 ! -name franka_assets -exec rm -rf {} +
find "$SITE" -name __pycache__ -type d -prune -exec rm -rf {} +

mkdir -p "$(dirname "$OUT")"
tar -C "$SITE" -cf - . | xz -T0 -6 > "$OUT.tmp"
mv "$OUT.tmp" "$OUT"
echo "$OUT: $(du -h "$OUT" | cut -f1) (Python $PYTHON_VERSION, $(du -sh "$SITE" | cut -f1) unpacked)"
