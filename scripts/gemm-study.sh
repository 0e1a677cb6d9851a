#!/usr/bin/env bash
# The GEMM study behind crates/kernels' choice (benches/gemm/README.md): the same f32 GEMM shapes
# through OpenBLAS (as detected, and with its core type forced), BLIS, oneDNN, the `gemm` crate
# and the kernels' oneDNN path, one thread, plus an AVX-512 FMA-loop peak.
# Needs: apt install gcc libopenblas-dev libblis-dev libdnnl-dev
set -euo pipefail
cd "$(dirname "$0")/.."
src=benches/gemm/gemm_study.c
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
gcc -O3 -o "$out/openblas" "$src" -I/usr/include/x86_64-linux-gnu/openblas-pthread \
    -L/usr/lib/x86_64-linux-gnu/openblas-pthread -lopenblas
gcc -O3 -o "$out/blis" "$src" -I/usr/include/x86_64-linux-gnu/openblas-pthread \
    -L/usr/lib/x86_64-linux-gnu/blis-openmp -Wl,-rpath,/usr/lib/x86_64-linux-gnu/blis-openmp -lblis
gcc -O3 -DUSE_DNNL -o "$out/dnnl" "$src" -ldnnl
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 BLIS_NUM_THREADS=1
v() { dpkg-query -W -f '${Version}' "$1" 2>/dev/null || echo '?'; }
"$out/openblas" "openblas-$(v libopenblas0-pthread)-detected"
OPENBLAS_CORETYPE=SkylakeX "$out/openblas" "openblas-$(v libopenblas0-pthread)-skylakex"
"$out/blis" "blis-$(v libblis4-openmp)"
"$out/dnnl" "onednn-$(v libdnnl2)"
cargo bench -q -p lodestar-kernels --bench gemm
cargo bench -q -p lodestar-kernels --bench gemm --features onednn
