#!/usr/bin/env bash
# CI's downloads, started in the background while clippy and the test build keep the cores busy:
# the Debian packages of the later phases (oneDNN, Slurm and munge, debootstrap), the container
# base image and the cluster test's hosts image (Slurm and moto inside; no build of ours). Each
# phase still installs what it lacks, so a failure here only costs the time it would have saved.
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive
t0=$SECONDS
apt-get update -qq
apt-get install -y -q --no-install-recommends libdnnl-dev slurm-wlm munge debootstrap >/dev/null
echo "packages in $((SECONDS - t0)) s"
t0=$SECONDS
bash scripts/base-image.sh lodestar-base:bookworm
echo "base image in $((SECONDS - t0)) s"
t0=$SECONDS
bash tests/cluster/hosts-image.sh >/dev/null
echo "cluster hosts' image in $((SECONDS - t0)) s"
