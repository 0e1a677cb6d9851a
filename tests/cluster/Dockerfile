# The hosts of the multi-host test (tests/cluster/run.sh): the lodestar image plus Slurm 22.05
# and munge from Debian's packages, and moto's S3 server (installed by pip on the build host into
# moto/, for Debian's python3). One image, three roles: `slurmctld`, `slurmd`, `s3`.
# The build context is a folder run.sh assembles; it is built with --network host (apt).
ARG BASE=lodestar:latest
FROM ${BASE}
USER root
RUN apt-get update -qq \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        slurm-wlm munge python3 curl procps >/dev/null \
    && rm -rf /var/lib/apt/lists/* \
    # One key for every host of this image: the cluster's shared secret.
    && dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none \
    && chown munge:munge /etc/munge/munge.key && chmod 0400 /etc/munge/munge.key \
    && mkdir -p /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /etc/lodestar
COPY moto /opt/moto
COPY slurm.conf /etc/slurm/slurm.conf
COPY slurm /opt/lodestar/slurm
COPY cluster.toml /etc/lodestar/cluster.toml
COPY entrypoint.sh /usr/local/bin/cluster-entrypoint
ENTRYPOINT ["/usr/local/bin/cluster-entrypoint"]
