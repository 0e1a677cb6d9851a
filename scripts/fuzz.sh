#!/usr/bin/env bash
# Runs the fuzz targets briefly (default 20 s each), seeded with a real shard.
# cargo-fuzz needs nightly features; RUSTC_BOOTSTRAP lets the stable toolchain build them,
# and `-s none` skips the sanitizer runtime that only nightly ships.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-20}
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
mkdir -p fuzz/corpus/shard_reader fuzz/corpus/manifest
# Seed corpus: a real shard and manifest written by the test suite's generator.
cargo run -q --release -p lodestar-cli -- generate --out target/fuzz-seed --shard-index 0 --num-shards 1 \
    --config pipeline/tiny.toml >/dev/null 2>&1 || true
cp target/fuzz-seed/shard-00000.mcap fuzz/corpus/shard_reader/ 2>/dev/null || true
cp target/fuzz-seed/manifest.json fuzz/corpus/manifest/ 2>/dev/null || true
for target in shard_reader manifest; do
    RUSTC_BOOTSTRAP=1 cargo fuzz run -s none "$target" -- -max_total_time="$seconds" -rss_limit_mb=2048 -max_len=2000000
done
