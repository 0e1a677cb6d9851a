#!/usr/bin/env bash
# The training loader's memory with a wide shuffle window: peak RSS of `lodestar train` over a
# dataset of large maps (401², 32 shards) with every shard in one window, beside the loader's
# bound (`training.loader_memory`) and its own estimate of the window (logged at the start).
#   bash scripts/bench-loader-memory.sh        (LODESTAR: the binary, default target/release/lodestar;
#                                               LODESTAR_BEFORE: another binary to compare, same run)
set -euo pipefail
cd "$(dirname "$0")/.."
binary=${LODESTAR:-target/release/lodestar}
[ -x "$binary" ] || { echo "$binary is missing: cargo build --release -p lodestar-cli"; exit 1; }
work=$(mktemp -d /tmp/lodestar-loader-memory.XXXXXX)
trap 'rm -rf "$work"' EXIT
cat >"$work/wide.toml" <<'TOML'
[dataset]
name = "wide"
seed = 5
num_shards = 32
maps_per_shard = 8
map_size = 401

[generation]
min_tasks = 3
max_tasks = 5
runs = 20

[model]
preset = "tiny"

[training]
steps = 24
batch_size = 8
shuffle_window = 32
validation_samples = 8
log_every = 8
checkpoint_every = 24
TOML
"$binary" generate --config "$work/wide.toml" --out "$work/data" >/dev/null 2>&1
echo "dataset: $(du -sh "$work/data" | cut -f1) in $(ls "$work/data"/*.mcap | wc -l) shards of 401² maps; training.shuffle_window = 32 (every shard)"
measure() { # NAME BINARY
    local name=$1 bin=$2
    /usr/bin/time -f '%M' -o "$work/$name.rss" env LODESTAR_LOG=info "$bin" train --config "$work/wide.toml" \
        --data "$work/data" --checkpoints "$work/ck-$name" >"$work/$name.out" 2>"$work/$name.err"
    local rss window note=""
    rss=$(tail -n1 "$work/$name.rss")
    window=$(grep -o '"window_bytes":[0-9]*' "$work/$name.err" | head -n1 | cut -d: -f2 || true)
    [ -n "$window" ] && note=" (the loader's window estimate $((window / 1048576)) MB; bound training.loader_memory $((2147483648 / 1048576)) MB)"
    echo "$name: peak RSS $((rss / 1024)) MB$note"
}
[ -n "${LODESTAR_BEFORE:-}" ] && measure before "$LODESTAR_BEFORE"
measure now "$binary"
# The same batches either way: the networks' tensors are identical after 24 steps (the headers'
# config_hash differs when the binaries' configs have different keys).
if [ -n "${LODESTAR_BEFORE:-}" ]; then
    python3 - "$work/ck-before/default/step-000024" "$work/ck-now/default/step-000024" <<'PY'
import struct, sys
def tensors(path):
    b = open(path, "rb").read()
    return b[8 + struct.unpack("<Q", b[:8])[0]:]
same = all(tensors(f"{sys.argv[1]}/{n}.safetensors") == tensors(f"{sys.argv[2]}/{n}.safetensors")
           for n in ("generator", "d_map", "d_point"))
print("the same network tensors after 24 steps" if same else "network tensors DIFFER")
PY
fi
