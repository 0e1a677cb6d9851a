#!/usr/bin/env bash
# Evaluates RUN's latest checkpoint; runs after the train job (--dependency=afterok).
#SBATCH --job-name=lodestar-eval
#SBATCH --output=lodestar-eval-%j.out
set -euo pipefail
config=${1:?config file}
data=${2:?evaluation dataset folder}
checkpoints=${3:?checkpoints folder}
run=${4:?run name}
latest=$(cat "$checkpoints/$run/latest")
exec "${LODESTAR:-lodestar}" eval --config "$config" --data "$data" --checkpoint "$checkpoints/$run/$latest"
