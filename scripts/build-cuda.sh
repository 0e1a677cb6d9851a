#!/usr/bin/env bash
# Builds `lodestar` with Candle's CUDA backend on a machine with no GPU and no CUDA toolkit, into
# target/cuda/build/release/lodestar. The CUDA compiler comes from PyPI (the 13.0 wheels unpack into
# one toolkit-shaped tree). Two fixes, both made here at build time, never committed:
#  1. candle-core 0.11.1 asks cudarc for `dynamic-linking`, and no wheel ships libcuda to link
#     against. A copy of candle-core from the cargo registry with that one feature word changed to
#     `dynamic-loading` (cudarc then opens the libraries when a device is made) is patched in. The
#     patch goes into a copy of the workspace, so the project's Cargo.lock never changes.
#  2. candle-kernels links `-lcudart`; the wheel has only libcudart_static.a. A `libcudart.a` link
#     to it goes on LIBRARY_PATH (the linker's search path; not RUSTFLAGS, which would rebuild
#     everything, including the 12-minute kernel compile).
# CUDA_COMPUTE_CAP defaults to 90 (H100/H200); the build takes ≈14 min on 2 cores.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
work=$root/target/cuda
venv=$work/venv
mkdir -p "$work"

if [ ! -x "$venv/bin/nvcc-ok" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps \
        nvidia-cuda-nvcc==13.0.88 nvidia-cuda-crt==13.0.88 nvidia-nvvm==13.0.88 \
        nvidia-cuda-runtime==13.0.96 nvidia-cuda-cccl==13.0.85
    touch "$venv/bin/nvcc-ok" && chmod +x "$venv/bin/nvcc-ok"
fi
cuda_root=$(echo "$venv"/lib/python3*/site-packages/nvidia/cu13)
[ -x "$cuda_root/bin/nvcc" ] || { echo "build-cuda: no nvcc under $cuda_root"; exit 1; }

# The patched candle-core, from the registry copy cargo already has.
manifest=$(cargo metadata --format-version 1 --locked |
    python3 -c 'import json,sys; print(next(p["manifest_path"] for p in json.load(sys.stdin)["packages"] if p["name"]=="candle-core"))')
# One copy per candle-core version, made once (a fresh copy would rebuild candle every time).
patched=$work/$(basename "$(dirname "$manifest")")
if [ ! -e "$patched/.patched" ]; then
    rm -rf "$patched" && cp -r "$(dirname "$manifest")" "$patched"
    grep -q '"dynamic-linking"' "$patched/Cargo.toml" || { echo "build-cuda: candle-core no longer asks for dynamic-linking; revisit this script"; exit 1; }
    sed -i 's/"dynamic-linking"/"dynamic-loading"/' "$patched/Cargo.toml"
    touch "$patched/.patched"
fi

# A copy of the workspace sources with the patch in its manifest.
mkdir -p "$work/src"
tar --exclude=./target --exclude=./.git -cf - . | tar -xf - -C "$work/src"
printf '\n[patch.crates-io]\ncandle-core = { path = "%s" }\n' "$patched" >> "$work/src/Cargo.toml"

mkdir -p "$work/lib"
ln -sf "$cuda_root/lib/libcudart_static.a" "$work/lib/libcudart.a"

export CUDA_ROOT=$cuda_root
export PATH=$cuda_root/bin:$PATH # cudarc runs `nvcc --version` to pick its bindings
export CUDA_COMPUTE_CAP=${CUDA_COMPUTE_CAP:-90}
export LIBRARY_PATH=$work/lib${LIBRARY_PATH:+:$LIBRARY_PATH}
export CARGO_TARGET_DIR=$work/build
cd "$work/src"
cargo build --release -p lodestar-cli --features cuda "$@"
echo "built $CARGO_TARGET_DIR/release/lodestar (CUDA, compute capability $CUDA_COMPUTE_CAP)"
