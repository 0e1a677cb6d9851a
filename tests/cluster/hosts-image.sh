#!/usr/bin/env bash
# Builds the multi-host test's hosts image without lodestar (tests/cluster/Dockerfile.hosts) and
# prints its tag: lodestar-cluster-hosts:<hash of its inputs>, skipped when that tag exists. It
# depends on no build of ours, so CI makes it beside the compiles (scripts/ci-prefetch.sh) and
# tests/cluster/run.sh only adds the binary.
#   bash tests/cluster/hosts-image.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
# moto's S3 server for Debian's python3 (3.11, as here): the pinned version, S3 only.
moto_pin=$(grep -m1 '^moto' scripts/test-requirements.txt | sed 's/\[server\]/[s3]/')
key=$({
    cat tests/cluster/Dockerfile.hosts
    sed -n '/AS runtime-base$/,/^FROM/p' Dockerfile
    echo "$moto_pin"
} | sha256sum | cut -c1-12)
tag=lodestar-cluster-hosts:$key
if ! docker image inspect "$tag" >/dev/null 2>&1; then
    bash scripts/base-image.sh lodestar-base:bookworm >&2
    docker build -q --build-arg BASE=lodestar-base:bookworm --target runtime-base \
        -t lodestar-runtime-base:bookworm . >/dev/null
    ctx=$(mktemp -d /tmp/lodestar-hosts.XXXXXX)
    trap 'rm -rf "$ctx"' EXIT
    cp tests/cluster/Dockerfile.hosts "$ctx/Dockerfile"
    python3 -m pip install --quiet --disable-pip-version-check --target "$ctx/moto" \
        "$moto_pin" flask==3.1.3 flask-cors==6.0.5 >"$ctx/pip.log" 2>&1 || {
        cat "$ctx/pip.log" >&2
        echo "pip install of moto for the hosts image failed" >&2
        exit 1
    }
    docker build -q --network host --build-arg BASE=lodestar-runtime-base:bookworm -t "$tag" "$ctx" >/dev/null
fi
echo "$tag"
