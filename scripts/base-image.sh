#!/usr/bin/env bash
# Builds the container base image from Debian packages, for machines without a registry:
# debootstrap a minimal bookworm root (with CA certificates) from the mirror this machine's apt
# uses, then `docker import` it. Users with registry access use debian:bookworm-slim instead.
#   bash scripts/base-image.sh [TAG]      (default lodestar-base:bookworm; skipped if it exists)
set -euo pipefail
tag=${1:-lodestar-base:bookworm}
if docker image inspect "$tag" >/dev/null 2>&1; then
    echo "$tag exists"
    exit 0
fi
command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -q --no-install-recommends debootstrap >/dev/null; }
# The mirror apt already uses here (deb822 sources first, then sources.list).
mirror=$(sed -n 's/^URIs: *\(http[^ ]*debian\)\/*$/\1/p' /etc/apt/sources.list.d/*.sources 2>/dev/null | head -n1)
[ -n "$mirror" ] || mirror=$(sed -n 's/^deb \(http[^ ]*debian\)\/* .*/\1/p' /etc/apt/sources.list 2>/dev/null | head -n1)
mirror=${mirror:-http://deb.debian.org/debian}
root=$(mktemp -d /tmp/lodestar-rootfs.XXXXXX)
trap 'rm -rf "$root"' EXIT
echo "debootstrap bookworm from $mirror"
debootstrap --variant=minbase --include=ca-certificates bookworm "$root" "$mirror" >/dev/null
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
tar -C "$root" -c . | docker import --change 'CMD ["/bin/bash"]' - "$tag" >/dev/null
echo "built $tag"
