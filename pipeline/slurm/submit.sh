#!/usr/bin/env bash
# Submits a dataset as a Slurm job array plus a manifest job that runs only if every task succeeded.
#   pipeline/slurm/submit.sh CONFIG OUT NUM_SHARDS [PARALLEL]
# Prints the two job ids. Set LODESTAR to the binary's path if it is not on PATH.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
config=$(realpath "${1:?config file}")
out=${2:?dataset folder}
num_shards=${3:?number of shards}
parallel=${4:-16}
mkdir -p "$out"
out=$(realpath "$out")
array=$(sbatch --parsable --array="0-$((num_shards - 1))%${parallel}" "$here/generate.sbatch" "$config" "$out" "$num_shards")
manifest=$(sbatch --parsable --dependency="afterok:${array}" "$here/manifest.sbatch" "$out")
echo "array ${array} manifest ${manifest}"
