#!/usr/bin/env bash
# Local-engine generation throughput at J = 1 and J = 2 on the default config (8 shards) and the
# per-shard overhead of process start and commit (a 1-map, 1-task, 1-run shard).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q --release -p lodestar-cli
L=target/release/lodestar
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# J = 1 on one core, J = 2 on both: the scaling efficiency of the engine.
RAYON_NUM_THREADS=1 $L generate --out "$work/j1" --jobs 1 --num-shards "${SHARDS:-8}"
$L generate --out "$work/j2" --jobs 2 --num-shards "${SHARDS:-8}"
cat > "$work/min.toml" <<'TOML'
[dataset]
name = "overhead"
seed = 1
num_shards = 32
maps_per_shard = 1
families = ["disks"]
map_size = 201
[generation]
min_tasks = 1
max_tasks = 1
min_distance = 50.0
max_attempts_per_task = 1000
runs = 1
step = 5.0
goal_bias = 0.05
goal_radius = 5.0
max_iterations = 20000
region_size = 64
line_width = 1
chunk_size = 262144
preview = true
TOML
start=$(date +%s.%N)
$L generate --config "$work/min.toml" --out "$work/min" --jobs 1 >/dev/null
end=$(date +%s.%N)
echo "per-shard overhead (process start + commit, 1 worker): $(echo "($end - $start) * 1000 / 32" | bc -l | cut -c1-6) ms"
