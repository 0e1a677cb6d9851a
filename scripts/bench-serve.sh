#!/usr/bin/env bash
# The planning service's load test: `lodestar serve` on loopback with one map of each family and
# the shipped tight-band model, then scripts/serve-load.py at 1, 2 and 8 clients, for exact
# queries (the point-robot default) and for guided ones (plan while predicting, 0.1 s budget).
# usage: scripts/bench-serve.sh [--requests N]   (needs target/release/lodestar)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/lodestar
requests=${2:-200}
work=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT
maps=()
for family in rectangles disks corridors rooms clutter; do
    "$bin" maps sample --family "$family" --seed 7 --png "$work/pic.png" --map-out "$work/$family.png" \
        --json "$work/$family.json" >/dev/null
    maps+=(--map "$family=$work/$family.png")
done
python3 - "$work" <<'PY'
import json, sys
work = sys.argv[1]
with open(f"{work}/exact.jsonl", "w") as exact, open(f"{work}/guided.jsonl", "w") as guided:
    for family in ["rectangles", "disks", "corridors", "rooms", "clutter"]:
        for t in json.load(open(f"{work}/{family}.json"))["tasks"]:
            q = {"map": family, "start": [t["start"]["x"], t["start"]["y"]], "goal": [t["goal"]["x"], t["goal"]["y"]]}
            exact.write(json.dumps(q) + "\n")
            guided.write(json.dumps({**q, "model": "tight", "time": 0.1}) + "\n")
PY
"$bin" serve --listen 127.0.0.1:0 "${maps[@]}" --model tight=models/near-optimal-tight-small >"$work/serve.out" &
pid=$!
for _ in $(seq 100); do grep -q "listening on" "$work/serve.out" 2>/dev/null && break; sleep 0.1; done
url=$(sed -n 's/^listening on \(http:[^ ]*\).*/\1/p' "$work/serve.out")
echo "== $(head -1 "$work/serve.out")"
echo "== exact queries (the default)"
python3 scripts/serve-load.py --url "$url" --queries "$work/exact.jsonl" --requests "$requests"
echo "== guided queries (model tight, plan while predicting, 0.1 s)"
python3 scripts/serve-load.py --url "$url" --queries "$work/guided.jsonl" --requests "$((requests / 4))"
