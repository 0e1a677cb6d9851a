#!/usr/bin/env bash
# Starts one host of the test cluster: `s3` (moto's S3 server on :5000), `slurmctld` or `slurmd`
# (each with its own munged). The daemons stay in the foreground so `docker kill` takes the
# whole host down at once, as a lost machine would.
set -euo pipefail
role=${1:?s3, slurmctld or slurmd}
start_munge() {
    mkdir -p /run/munge && chown munge:munge /run/munge && chmod 0755 /run/munge
    runuser -u munge -- /usr/sbin/munged --force
    for _ in $(seq 50); do [ -S /run/munge/munge.socket.2 ] && return; sleep 0.1; done
    echo "munged did not start" >&2; exit 1
}
case "$role" in
    s3) exec env PYTHONPATH=/opt/moto python3 -m moto.server -H 0.0.0.0 -p 5000 ;;
    slurmctld) start_munge; exec slurmctld -D -i ;;
    slurmd) start_munge; exec slurmd -D -N "$(hostname -s)" ;;
    *) echo "unknown role $role" >&2; exit 2 ;;
esac
