#!/usr/bin/env bash
# Runs every fuzz target briefly (default 20 s each), seeded from fuzz/seeds/ (committed inputs:
# real files and every crash found so far, kept as regression inputs) plus a freshly written shard.
# cargo-fuzz needs nightly features; RUSTC_BOOTSTRAP lets the stable toolchain build them,
# and `-s none` skips the sanitizer runtime that only nightly ships.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-20}
t0=$SECONDS
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
targets="shard_reader manifest sample_decoder map_movingai map_ros_yaml map_png region_png"
# --build-only: install cargo-fuzz and build every target, run nothing (CI does this beside its
# compiles, so the run that follows starts at once: `cargo fuzz run` finds them up to date).
if [ "${1:-}" = --build-only ]; then
    RUSTC_BOOTSTRAP=1 cargo fuzz build -s none
    echo "cargo-fuzz and the fuzz targets built in $((SECONDS - t0)) s"
    exit 0
fi
for target in $targets; do mkdir -p "fuzz/corpus/$target"; done
# Seed corpus: a real shard and manifest written by the test suite's generator, and the
# committed seeds (fixtures and regression inputs) of every target.
# LODESTAR names a built binary (CI passes the test build's); without it, cargo builds one.
lodestar=${LODESTAR:-}
if [ -z "$lodestar" ]; then cargo build -q --release -p lodestar-cli; lodestar=target/release/lodestar; fi
"$lodestar" generate --out target/fuzz-seed --shard-index 0 --num-shards 1 \
    --config pipeline/tiny.toml >/dev/null 2>&1 || true
cp target/fuzz-seed/shard-00000.mcap fuzz/corpus/shard_reader/ 2>/dev/null || true
cp target/fuzz-seed/manifest.json fuzz/corpus/manifest/ 2>/dev/null || true
for target in $targets; do
    if [ -d "fuzz/seeds/$target" ]; then cp fuzz/seeds/"$target"/* "fuzz/corpus/$target/"; fi
done
for target in $targets; do
    RUSTC_BOOTSTRAP=1 cargo fuzz run -s none "$target" "fuzz/corpus/$target" -- \
        -max_total_time="$seconds" -rss_limit_mb=2048 -max_len=2000000
done
