#!/usr/bin/env bash
# A real single-node Slurm cluster runs the generation array script; its shards and manifest
# must equal, byte for byte, those of the local engine for the same config. Then the whole chain
# (array → manifest → train → eval, --dependency=afterok) runs on it and must leave an evaluation.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
work=$(mktemp -d /tmp/lodestar-slurm.XXXXXX)
# By absolute path: the script changes into $work below, and the daemons must stop whatever the exit.
trap 'bash "$root/tests/slurm/local-cluster.sh" down >/dev/null 2>&1 || true' EXIT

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
# MaxArraySize 3 for this submission: the 4 shards go as two chunked arrays, one manifest job.
read -r _ array _ manifest < <(LODESTAR_MAX_ARRAY_SIZE=3 bash "$root/pipeline/slurm/submit.sh" "$config" "$work/slurm" 4 2)
echo "submitted arrays $array, manifest job $manifest"
[ "$(echo "$array" | tr ',' '\n' | wc -l)" -eq 2 ] || { echo "expected two chunked arrays, got $array"; exit 1; }
for _ in $(seq 1 180); do
    [ -z "$(squeue -h -j "$array,$manifest" 2>/dev/null)" ] && break
    sleep 1
done
state=$(scontrol show job "$manifest" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n1)
[ "$state" = "COMPLETED" ] || { echo "manifest job ended $state"; cat "$work"/lodestar-*.out || true; exit 1; }
diff -r "$work/local" "$work/slurm"
echo "slurm array output is byte-identical to the local engine's ($(ls "$work/slurm" | wc -l) files)"

# The chain: evaluation set first (the local engine), then the four dependent jobs.
"$LODESTAR" generate --config "$config" --out "$work/chain/shards/eval" --jobs 2 --eval-set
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

# The stop signal: Slurm warns the batch script with USR1 (scancel --signal=USR1 --batch stands
# in for the time limit's `--signal=B:USR1@120`); train.sbatch passes it on, the trainer
# checkpoints and exits 75, the script requeues the job, and the requeued job resumes to the
# end with the same weights as one uninterrupted run.
long=$work/long.toml
{ cat "$config"; printf '\n'; } | sed 's/^steps = 3$/steps = 20/; s/^checkpoint_every = 1$/checkpoint_every = 1000/' > "$long"
grep -q '^steps = 20$' "$long" && grep -q '^checkpoint_every = 1000$' "$long"
job=$(sbatch --parsable "$root/pipeline/slurm/train.sbatch" "$long" "$work/slurm" "$work/signal" run)
for _ in $(seq 1 300); do
    grep -q '"kind":"train"' "$work/signal/run/metrics.jsonl" 2>/dev/null && break
    sleep 0.2
done
scancel --signal=USR1 --batch "$job"
for _ in $(seq 1 300); do
    state=$(scontrol show job "$job" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n1)
    [ "$state" = "COMPLETED" ] && break
    case "$state" in FAILED|CANCELLED|TIMEOUT|NODE_FAIL) echo "train job ended $state"; cat "$work"/lodestar-train-*.out; exit 1 ;; esac
    sleep 1
done
[ "$state" = "COMPLETED" ] || { echo "train job still $state"; cat "$work"/lodestar-train-*.out; exit 1; }
restarts=$(scontrol show job "$job" | sed -n 's/.*Restarts=\([0-9]*\).*/\1/p' | head -n1)
grep -q "requeueing job $job" "$work/lodestar-train-$job.out" && [ "${restarts:-0}" -ge 1 ] \
    || { echo "the job was not requeued (restarts ${restarts:-?})"; cat "$work/lodestar-train-$job.out"; exit 1; }
test "$(cat "$work/signal/run/latest")" = step-000020
LODESTAR_LOG=warn "$LODESTAR" train --config "$long" --data "$work/slurm" --checkpoints "$work/signal" --run straight >/dev/null
for f in generator.safetensors d_map.safetensors d_point.safetensors optimizer.safetensors; do
    cmp "$work/signal/run/step-000020/$f" "$work/signal/straight/step-000020/$f"
done
echo "slurm stop signal: checkpointed, requeued ($restarts restart) and resumed to the same weights as one run"
