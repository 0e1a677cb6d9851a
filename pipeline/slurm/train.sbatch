#!/usr/bin/env bash
# Trains (or resumes) RUN on a dataset; runs after the manifest job (--dependency=afterok).
#SBATCH --job-name=lodestar-train
#SBATCH --output=lodestar-train-%j.out
set -euo pipefail
config=${1:?config file}
data=${2:?dataset folder}
checkpoints=${3:?checkpoints folder}
run=${4:?run name}
exec "${LODESTAR:-lodestar}" train --config "$config" --data "$data" --checkpoints "$checkpoints" --run "$run" --resume
