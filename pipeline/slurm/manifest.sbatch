#!/usr/bin/env bash
# Runs after the whole array succeeded (--dependency=afterok): builds OUT/manifest.json.
#SBATCH --job-name=lodestar-manifest
#SBATCH --output=lodestar-manifest-%j.out
set -euo pipefail
out=${1:?dataset folder}
exec "${LODESTAR:-lodestar}" shards index "$out"
