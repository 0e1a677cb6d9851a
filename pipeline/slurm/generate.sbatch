#!/usr/bin/env bash
# One array task = one lodestar worker = one shard, chosen by SLURM_ARRAY_TASK_ID.
# Submit with submit.sh, or by hand:
#   sbatch --array=0-$((N-1))%P pipeline/slurm/generate.sbatch CONFIG OUT N
# A task that exits 3 (bad config, a shard committed by another config) will fail again on any
# retry: do not requeue it. Any other failure is safe to rerun: committed shards are skipped.
#SBATCH --job-name=lodestar-generate
#SBATCH --cpus-per-task=1
#SBATCH --output=lodestar-generate-%A_%a.out
set -euo pipefail
config=${1:?config file}
out=${2:?dataset folder or URL}
num_shards=${3:?number of shards}
lodestar=${LODESTAR:-lodestar}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "$lodestar" generate --config "$config" --out "$out" --num-shards "$num_shards" --shard-index auto
