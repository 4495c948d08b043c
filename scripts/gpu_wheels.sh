#!/usr/bin/env bash
# Fetch, on a machine with network, the wheels a GPU machine without network needs to run the
# benchmark suite (scripts/gpu_bench.sh): Taichi and its pure-Python dependencies. numpy is
# fetched too unless NO_NUMPY=1 (most GPU images have it). The folder .whl/ is git-ignored.
#   scripts/gpu_wheels.sh [PYTHON_VERSION]      (default 3.12: the Python of the GPU machine)
set -euo pipefail
cd "$(dirname "$0")/.."
py="${1:-3.12}"
plat=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64)
pkgs=(taichi==1.7.4 colorama dill rich markdown-it-py mdurl pygments)
[ "${NO_NUMPY:-0}" = 1 ] || pkgs+=(numpy)
mkdir -p .whl
python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$py" --implementation cp \
    "${plat[@]}" -d .whl "${pkgs[@]}"
du -sh .whl
