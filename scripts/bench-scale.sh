#!/usr/bin/env bash
# The README's scaling figures: per-stage throughput on this host and the object-store requests
# each stage makes per shard, counted from a real S3 server's request log (moto, whose HTTP
# server logs one line per request).
#   bash scripts/bench-scale.sh [NUM_SHARDS]    (default 16; needs moto: scripts/test.sh's .venv)
# Set LODESTAR to the binary (default target/release/lodestar). With LATENCY_MS=20, the manifest
# build and verification run again through a proxy that delays every request (a store 20 ms away).
set -euo pipefail
cd "$(dirname "$0")/.."
shards=${1:-16}
binary=${LODESTAR:-target/release/lodestar}
[ -x "$binary" ] || { echo "$binary is missing: cargo build --release -p lodestar-cli"; exit 1; }
python=${PYTHON:-python3}
[ -x .venv/bin/python ] && python=.venv/bin/python
work=$(mktemp -d /tmp/lodestar-scale.XXXXXX)
port=$($python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
$python -m moto.server -H 127.0.0.1 -p "$port" 2>"$work/requests.log" >/dev/null &
moto=$!
trap 'kill $moto 2>/dev/null; rm -rf "$work"' EXIT
for _ in $(seq 100); do curl -s "http://127.0.0.1:$port" >/dev/null && break; sleep 0.1; done
curl -sf -X PUT "http://127.0.0.1:$port/bench" >/dev/null
export AWS_ACCESS_KEY_ID=bench AWS_SECRET_ACCESS_KEY=bench AWS_REGION=us-east-1 \
    AWS_ENDPOINT=http://127.0.0.1:$port AWS_ALLOW_HTTP=true LODESTAR_LOG=warn
url=s3://bench/data
# What a Slurm array or an Indexed Job runs: one worker process per shard, here two at a time.
workers() {
    seq 0 $((shards - 1)) | RAYON_NUM_THREADS=1 xargs -P 2 -I{} "$binary" generate --out "$url" --num-shards "$shards" --shard-index {}
}

# stage NAME CMD...: times CMD and counts the requests it made, by method.
stage() {
    local name=$1; shift
    local before after t
    before=$(wc -l <"$work/requests.log")
    t=$(date +%s.%N)
    "$@" >"$work/$name.out"
    t=$(echo "$(date +%s.%N) - $t" | bc)
    sleep 0.2
    after=$(wc -l <"$work/requests.log")
    local counts
    # (moto colours the lines of 4xx answers: the escapes go first)
    counts=$(sed -n "$((before + 1)),${after}p" "$work/requests.log" | sed 's/\x1b\[[0-9;]*m//g' | grep -o '"[A-Z]* /[^ ]*' \
        | awk '{m = substr($1, 2); if ($2 ~ /list-type|delimiter|prefix=/) m = "LIST"; n[m]++} END {for (k in n) printf "%s %d, ", k, n[k]}')
    printf '%-10s %8.2f s  requests: %s\n' "$name" "$t" "${counts%, }"
    echo "$name $t" >>"$work/times"
}

echo "$shards shards of pipeline/default.toml, one host (2 cores), moto on loopback"
stage generate workers
stage index "$binary" shards index "$url"
stage verify "$binary" shards verify "$url"
# The same two on one thread: what the single-core manifest job did before it checked shards in
# parallel (its requests still overlap).
stage index-1t env RAYON_NUM_THREADS=1 "$binary" shards index "$url"
stage verify-1t env RAYON_NUM_THREADS=1 "$binary" shards verify "$url"
samples=$(sed -n 's/.*: \([0-9]*\) shards, \([0-9]*\) samples.*/\2/p' "$work/index.out")
stage train "$binary" train --config pipeline/tiny.toml --data "$url" --checkpoints "$work/ck" --batch-size 16 --steps 10 --checkpoint-every 10
if [ -n "${LATENCY_MS:-}" ]; then
    $python scripts/slow-proxy.py $((port + 1)) "$port" "$(echo "scale=3; $LATENCY_MS / 1000" | bc)" &
    proxy=$!
    trap 'kill $moto $proxy 2>/dev/null; rm -rf "$work"' EXIT
    sleep 1
    export AWS_ENDPOINT=http://127.0.0.1:$((port + 1))
    echo "through a proxy adding ${LATENCY_MS} ms to every request:"
    stage index+${LATENCY_MS}ms "$binary" shards index "$url"
    stage verify+${LATENCY_MS}ms "$binary" shards verify "$url"
    stage index-1t+${LATENCY_MS}ms env RAYON_NUM_THREADS=1 "$binary" shards index "$url"
    stage verify-1t+${LATENCY_MS}ms env RAYON_NUM_THREADS=1 "$binary" shards verify "$url"
fi
echo "samples: $samples ($(echo "scale=1; $samples / $shards" | bc) per shard)"
awk -v s="$samples" '$1 != "train" {printf "  %-9s %9.0f samples/s\n", $1, s / $2}' "$work/times"
