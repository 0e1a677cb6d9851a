#!/usr/bin/env bash
# A real single-node Slurm cluster runs the generation array script; its shards and manifest
# must equal, byte for byte, those of the local engine for the same config. Then the whole chain
# (array → manifest → train → eval, --dependency=afterok) runs on it and must leave an evaluation.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
work=$(mktemp -d /tmp/lodestar-slurm.XXXXXX)
trap 'bash tests/slurm/local-cluster.sh down >/dev/null 2>&1 || true' EXIT

# LODESTAR names a built binary (CI passes the test build's, which saves a release build of the
# whole workspace); without it, build one.
if [ -z "${LODESTAR:-}" ]; then
    cargo build -q --release -p lodestar-cli
    LODESTAR=$root/target/release/lodestar
fi
export LODESTAR
config=$root/pipeline/tiny.toml

"$LODESTAR" generate --config "$config" --out "$work/local" --jobs 2 --num-shards 4

bash tests/slurm/local-cluster.sh up
eval "$(bash tests/slurm/local-cluster.sh env)"
cd "$work"
read -r _ array _ manifest < <(bash "$root/pipeline/slurm/submit.sh" "$config" "$work/slurm" 4 2)
echo "submitted array $array, manifest job $manifest"
for _ in $(seq 1 180); do
    [ -z "$(squeue -h -j "$array,$manifest" 2>/dev/null)" ] && break
    sleep 1
done
state=$(scontrol show job "$manifest" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n1)
[ "$state" = "COMPLETED" ] || { echo "manifest job ended $state"; cat "$work"/lodestar-*.out || true; exit 1; }
diff -r "$work/local" "$work/slurm"
echo "slurm array output is byte-identical to the local engine's ($(ls "$work/slurm" | wc -l) files)"

# The chain: evaluation set first (the local engine), then the four dependent jobs.
"$LODESTAR" generate --config "$config" --out "$work/chain/shards/eval" --jobs 2 --num-shards 1 --seed 1000007
read -r _ a _ m _ t _ e < <(bash "$root/pipeline/slurm/chain.sh" "$config" "$work/chain" 3 2 slurm)
echo "submitted chain: array $a, manifest $m, train $t, eval $e"
for _ in $(seq 1 600); do
    [ -z "$(squeue -h -j "$a,$m,$t,$e" 2>/dev/null)" ] && break
    sleep 1
done
for job in "$m" "$t" "$e"; do
    state=$(scontrol show job "$job" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n1)
    [ "$state" = "COMPLETED" ] || { echo "chain job $job ended $state"; cat "$work"/lodestar-*.out || true; exit 1; }
done
latest=$(cat "$work/chain/checkpoints/slurm/latest")
test -s "$work/chain/checkpoints/slurm/$latest/eval/eval.json"
test "$(wc -l < "$work/chain/checkpoints/leaderboard.jsonl")" -eq 1
echo "slurm chain: trained $latest and evaluated it ($(wc -l < "$work/chain/checkpoints/leaderboard.jsonl") leaderboard line)"
