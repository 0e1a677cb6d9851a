#!/usr/bin/env bash
# Evaluates RUN's latest checkpoint; runs after the train job (--dependency=afterok).
# CHECKPOINTS may be an object-store URL (s3://bucket/runs): the run's URL names its `latest`,
# and the report goes to eval/RUN-step-NNNNNN in the job's working folder.
#SBATCH --job-name=lodestar-eval
#SBATCH --output=lodestar-eval-%j.out
set -euo pipefail
config=${1:?config file}
data=${2:?evaluation dataset folder or URL}
checkpoints=${3:?checkpoints folder or URL}
run=${4:?run name}
case "$checkpoints" in
    *://*) checkpoint=$checkpoints/$run ;;
    *) checkpoint=$checkpoints/$run/$(cat "$checkpoints/$run/latest") ;;
esac
exec "${LODESTAR:-lodestar}" eval --config "$config" --data "$data" --checkpoint "$checkpoint"
