# The lodestar image: the `lodestar` binary, CA certificates (object stores over HTTPS), a
# non-root user, `ENTRYPOINT ["lodestar"]`. One name everywhere: lodestar:latest (push it to your
# registry and edit the image in pipeline/k8s/*.yaml).
#
# With registry access, the binary is built inside (Rust toolchain image, then the slim runtime):
#   docker build --build-arg LODESTAR_COMMIT=$(git rev-parse --short=12 HEAD) \
#       -t lodestar:latest .
# Without one (this project's machines), the base comes from Debian packages and the binary from
# the host; only the stages named are built:
#   bash scripts/base-image.sh
#   docker build --build-arg BASE=lodestar-base:bookworm --target prebuilt \
#       --build-arg BINARY=target/release/lodestar -t lodestar:latest .
ARG BASE=debian:bookworm-slim
ARG RUST=rust:1.90-bookworm

FROM ${BASE} AS runtime-base
RUN if [ ! -s /etc/ssl/certs/ca-certificates.crt ]; then \
        apt-get update && apt-get install -y --no-install-recommends ca-certificates \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
    && useradd --system --uid 10001 --user-group --create-home --home-dir /home/lodestar lodestar \
    && mkdir -p /work && chown lodestar:lodestar /work
WORKDIR /work
USER 10001:10001
ENTRYPOINT ["lodestar"]

# The host-built binary (BINARY, relative to the build context).
FROM runtime-base AS prebuilt
ARG BINARY=target/release/lodestar
# COPY keeps the file's mode: the binary stays executable.
COPY ${BINARY} /usr/local/bin/lodestar

# The toolchain stage (after `prebuilt`, so that the classic builder, which builds every stage
# before its --target, never needs the Rust image for `--target prebuilt`).
FROM ${RUST} AS builder
# The context has no .git: pass --build-arg LODESTAR_COMMIT=$(git rev-parse --short=12 HEAD).
ARG LODESTAR_COMMIT=unknown
ENV LODESTAR_COMMIT=${LODESTAR_COMMIT}
WORKDIR /src
COPY . .
RUN cargo build --release -p lodestar-cli && cp target/release/lodestar /lodestar

# The default target: the binary built in the builder stage.
FROM runtime-base AS runtime
COPY --from=builder /lodestar /usr/local/bin/lodestar
