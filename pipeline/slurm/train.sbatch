#!/usr/bin/env bash
# Trains (or resumes) RUN on a dataset; runs after the manifest job (--dependency=afterok).
#   sbatch pipeline/slurm/train.sbatch CONFIG DATA CHECKPOINTS RUN   (CHECKPOINTS: a folder or s3://…)
# On a GPU node: sbatch --gres=gpu:1 --export=ALL,LODESTAR_DEVICE=cuda … (a binary built with
# --features cuda). Before the time limit or a preemption, Slurm signals this script (USR1, 120 s
# ahead); it passes the signal on, the trainer writes a checkpoint after its current step and
# exits 75, and the script requeues the job, which resumes from that checkpoint bit-exactly.
#SBATCH --job-name=lodestar-train
#SBATCH --output=lodestar-train-%j.out
#SBATCH --open-mode=append
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --signal=B:USR1@120
set -euo pipefail
config=${1:?config file}
data=${2:?dataset folder or URL}
checkpoints=${3:?checkpoints folder or object-store URL}
run=${4:?run name}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-2}
"${LODESTAR:-lodestar}" train --config "$config" --data "$data" --checkpoints "$checkpoints" --run "$run" \
    --resume --device "${LODESTAR_DEVICE:-cpu}" &
trainer=$!
stopping=0
trap 'stopping=1; kill -USR1 "$trainer" 2>/dev/null || true' USR1
# `wait` returns early when the trap fires; then wait again for the trainer's own exit.
status=0
wait "$trainer" || status=$?
if [ "$stopping" = 1 ]; then
    status=0
    wait "$trainer" || status=$?
fi
if [ "$stopping" = 1 ] && [ "$status" = 75 ]; then
    echo "stopped with a checkpoint; requeueing job ${SLURM_JOB_ID}"
    scontrol requeue "${SLURM_JOB_ID}"
    exit 0
fi
exit "$status"
