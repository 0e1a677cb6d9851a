#!/usr/bin/env bash
# Scores one checkpoint at several read-out thresholds (`model.threshold`), as the study chose
# the shipped models' thresholds: each threshold gets a copy of the checkpoint whose meta.json
# names it (the weights are shared by hard links), scored by `lodestar eval` on DATA.
#
#   bash scripts/threshold-sweep.sh CONFIG CHECKPOINT DATA OUT THRESHOLD ...
#
# Writes OUT/t<THRESHOLD>/eval.json and report.md; `python3 scripts/study-table.py OUT` does not
# apply (no runs), the sweep's own table is printed at the end. A rerun keeps finished ones.
set -euo pipefail
cd "$(dirname "$0")/.."
L=${LODESTAR:-target/release/lodestar}
[ -x "$L" ] || cargo build -q --release -p lodestar-cli
[ $# -ge 5 ] || { sed -n 2,9p "$0" >&2; exit 2; }
config=$1 checkpoint=$2 data=$3 out=$4
shift 4
mkdir -p "$out"
for t in "$@"; do
  dir="$out/t$t"
  [ -f "$dir/eval.json" ] && continue
  copy="$out/checkpoint-t$t"
  rm -rf "$copy" && mkdir -p "$copy"
  for f in "$checkpoint"/*.safetensors; do ln "$f" "$copy/" 2>/dev/null || cp "$f" "$copy/"; done
  python3 - "$checkpoint/meta.json" "$copy/meta.json" "$t" <<'PY'
import json, sys
meta = json.load(open(sys.argv[1]))
meta["model"]["threshold"] = float(sys.argv[3])
json.dump(meta, open(sys.argv[2], "w"), indent=2)
PY
  "$L" eval --config "$config" --checkpoint "$copy" --data "$data" --out "$dir"
done
python3 - "$out" "$@" <<'PY'
import json, pathlib, sys
root = pathlib.Path(sys.argv[1])
print("| threshold | strict after post-processing / own output | time / nodes to 1.01·c* (reached) | to 1.05·c* |")
print("|---|---|---|---|")
for t in sys.argv[2:]:
    e = json.loads((root / f"t{t}" / "eval.json").read_text())
    s = e["sets"][0]
    c = s["connectivity"]
    row = [t, f"{100 * c['predicted']['strict']:.1f}% / {100 * c['predicted_raw']['strict']:.1f}%"]
    for eps in ("0.01", "0.05"):
        p = s["rrt_star"]["predicted"]["near_optimal"][eps]
        sp = p["speedups"][p["strongest_by_seconds"]]
        # Against the exact planner there is no node count to compare (it grows no tree).
        nodes = "–" if sp["nodes"] is None else f"×{sp['nodes']:.2f}"
        row.append(f"×{sp['seconds']:.2f} / {nodes}" + (f" ({100 * p['reached_share']:.1f}%)" if eps == "0.01" else ""))
    print("| " + " | ".join(row) + " |")
PY
