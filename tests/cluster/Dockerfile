# The hosts of the multi-host test (tests/cluster/run.sh): the hosts' image
# (tests/cluster/Dockerfile.hosts: Slurm, munge, moto) plus the host-built lodestar binary and
# the cluster's configs. One image, three roles: `slurmctld`, `slurmd`, `s3`. The build context
# is a folder run.sh assembles.
ARG HOSTS
FROM ${HOSTS}
# COPY keeps the file's mode: the binary stays executable.
COPY lodestar /usr/local/bin/lodestar
COPY slurm.conf /etc/slurm/slurm.conf
COPY slurm /opt/lodestar/slurm
COPY cluster.toml /etc/lodestar/cluster.toml
COPY entrypoint.sh /usr/local/bin/cluster-entrypoint
ENTRYPOINT ["/usr/local/bin/cluster-entrypoint"]
