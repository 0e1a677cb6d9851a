#!/usr/bin/env bash
# The whole pipeline as a Slurm chain: generation array → manifest → train → eval, each step
# submitted with --dependency=afterok on the one before, so a failure stops the chain.
#   pipeline/slurm/chain.sh CONFIG WORKDIR NUM_SHARDS [PARALLEL] [RUN]
# Evaluates on WORKDIR/shards/eval (generate it once: submit.sh --eval-set CONFIG WORKDIR/shards/eval N,
# or lodestar generate --config CONFIG --eval-set --out WORKDIR/shards/eval).
# Prints the four job ids. Set LODESTAR to the binary's path if it is not on PATH.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
config=$(realpath "${1:?config file}")
workdir=${2:?work folder}
num_shards=${3:?number of shards}
parallel=${4:-16}
run=${5:-slurm}
mkdir -p "$workdir/shards" "$workdir/checkpoints"
workdir=$(realpath "$workdir")
data=$workdir/shards/train
read -r _ array _ manifest < <(bash "$here/submit.sh" "$config" "$data" "$num_shards" "$parallel")
train=$(sbatch --parsable --dependency="afterok:${manifest}" "$here/train.sbatch" "$config" "$data" "$workdir/checkpoints" "$run")
eval=$(sbatch --parsable --dependency="afterok:${train}" "$here/eval.sbatch" "$config" "$workdir/shards/eval" "$workdir/checkpoints" "$run")
echo "array ${array} manifest ${manifest} train ${train} eval ${eval}"
