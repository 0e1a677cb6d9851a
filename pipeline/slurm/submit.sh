#!/usr/bin/env bash
# Submits a dataset as Slurm job arrays plus a manifest job that runs only if every task succeeded.
#   pipeline/slurm/submit.sh [--seed S | --eval-set] CONFIG OUT NUM_SHARDS [PARALLEL]
# OUT is a folder every node sees, or an object-store URL (s3://bucket/prefix, gs://…, az://…).
# --seed overrides dataset.seed; --eval-set makes the config's held-out evaluation set (the one
# `lodestar run` makes). An array longer than the cluster's MaxArraySize is submitted in chunks
# (LODESTAR_MAX_ARRAY_SIZE overrides what scontrol reports). Prints the array job ids (comma-
# separated) and the manifest job id. Set LODESTAR to the binary's path if it is not on PATH.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
extra=()
while [ $# -gt 0 ]; do
    case "$1" in
        --seed) extra+=(--seed "${2:?--seed needs a value}"); shift 2 ;;
        --eval-set) extra+=(--eval-set); shift ;;
        --) shift; break ;;
        -*) echo "submit.sh: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
config=$(realpath "${1:?config file}")
out=${2:?dataset folder or URL}
num_shards=${3:?number of shards}
parallel=${4:-16}
case "$out" in
    *://*) ;; # an object store: nothing to create, and realpath would make it a local folder
    *) mkdir -p "$out"; out=$(realpath "$out") ;;
esac
max=${LODESTAR_MAX_ARRAY_SIZE:-$(scontrol show config | sed -n 's/^MaxArraySize *= *\([0-9]*\).*/\1/p')}
max=${max:-1001}
# Array indices run 0..MaxArraySize-1: chunk k covers shards k·max … and tells the worker its
# offset.
arrays=()
for ((first = 0; first < num_shards; first += max)); do
    count=$((num_shards - first < max ? num_shards - first : max))
    arrays+=("$(sbatch --parsable --array="0-$((count - 1))%${parallel}" \
        --export="ALL,LODESTAR_SHARD_OFFSET=${first}" \
        "$here/generate.sbatch" "$config" "$out" "$num_shards" "${extra[@]}")")
done
ids=$(IFS=,; echo "${arrays[*]}")
manifest=$(sbatch --parsable --dependency="afterok:$(IFS=:; echo "${arrays[*]}")" "$here/manifest.sbatch" "$out")
echo "array ${ids} manifest ${manifest}"
