#!/usr/bin/env bash
# One array task = one lodestar worker = one shard: SLURM_ARRAY_TASK_ID plus LODESTAR_SHARD_OFFSET
# (set by submit.sh when an array is split into chunks of MaxArraySize; 0 otherwise).
# Submit with submit.sh, or by hand:
#   sbatch --array=0-$((N-1))%P pipeline/slurm/generate.sbatch CONFIG OUT N [--seed S | --eval-set]
# A task that exits 3 (bad config, a shard committed by another config) will fail again on any
# retry: do not requeue it. Any other failure is safe to rerun: committed shards are skipped.
#SBATCH --job-name=lodestar-generate
#SBATCH --cpus-per-task=1
#SBATCH --output=lodestar-generate-%A_%a.out
set -euo pipefail
config=${1:?config file}
out=${2:?dataset folder or URL}
num_shards=${3:?number of shards}
shift 3
lodestar=${LODESTAR:-lodestar}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
index=$((${SLURM_ARRAY_TASK_ID:?run as an array task} + ${LODESTAR_SHARD_OFFSET:-0}))
exec "$lodestar" generate --config "$config" --out "$out" --num-shards "$num_shards" --shard-index "$index" "$@"
