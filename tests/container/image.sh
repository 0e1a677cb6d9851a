#!/usr/bin/env bash
# The container image as CI can build it (no registry): the base from Debian packages
# (scripts/base-image.sh), the `prebuilt` stage with the host-built binary. The image must run
# as a non-root user, carry CA certificates, and generate a dataset byte-identical to the host's
# local engine for the same config.
#   LODESTAR=/path/to/lodestar bash tests/container/image.sh   (a binary inside the repository)
set -euo pipefail
cd "$(dirname "$0")/../.."
binary=$(realpath "${LODESTAR:?LODESTAR names the binary to put in the image}")
rel=$(realpath --relative-to=. "$binary")
case "$rel" in ../*) echo "$binary is outside the build context"; exit 1 ;; esac
bash scripts/base-image.sh lodestar-base:bookworm
docker build -q --build-arg BASE=lodestar-base:bookworm --target prebuilt \
    --build-arg BINARY="$rel" -t lodestar:latest . >/dev/null
docker run --rm lodestar:latest --version
uid=$(docker run --rm --entrypoint id lodestar:latest -u)
[ "$uid" != 0 ] || { echo "the image runs as root"; exit 1; }
docker run --rm --entrypoint test lodestar:latest -s /etc/ssl/certs/ca-certificates.crt
work=$(mktemp -d /tmp/lodestar-image.XXXXXX)
trap 'rm -rf "$work"' EXIT
chmod 0777 "$work"
LODESTAR_LOG=warn "$binary" generate --config pipeline/tiny.toml --out "$work/host" --jobs 2 >/dev/null
docker run --rm -e LODESTAR_LOG=warn -v "$PWD/pipeline:/config:ro" -v "$work:/out" lodestar:latest \
    generate --config /config/tiny.toml --out /out/container --jobs 2 >/dev/null
diff -r "$work/host" "$work/container"
echo "image lodestar:latest: runs as uid $uid, has CA certificates, and its dataset equals the host's ($(ls "$work/container" | wc -l) files)"
