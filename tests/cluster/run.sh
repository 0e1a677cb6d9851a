#!/usr/bin/env bash
# Multi-host generation for real (run by .ci/run): Compose starts a Slurm controller, two compute
# hosts and an S3 server (moto), each a container with its own filesystem. The test submits
# pipeline/slurm/submit.sh from the controller with an s3:// destination, twice, each time losing
# a compute host while it runs a task:
#   1. a kill (`docker kill node1`): a machine that dies;
#   2. a partition (`docker network disconnect` of node1, its process still running) and, while
#      the array goes on, a store outage (`docker pause` of the S3 server for 8 s); then the
#      network heals, and the partitioned host's task comes back while the test watches the store.
# Each time it checks that
#   - Slurm requeues the lost task and the array completes on the other host;
#   - the manifest job starts only after every shard is committed, and `shards verify` passes;
#   - every object is byte-identical to the local engine's output for the same config;
#   - no object under a final name is ever partial (a watcher opens each one as it appears);
#   - the healed host's late task changes no object (create-only puts: it loses cleanly);
#   - with the host back, a second array over the same destination changes nothing.
#   LODESTAR=/path/to/lodestar bash tests/cluster/run.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
binary=$(realpath "${LODESTAR:?LODESTAR names the host-built lodestar binary}")
project=lodestar-cluster-$$
compose=(docker-compose -p "$project" -f tests/cluster/compose.yaml)
num_shards=$(sed -n 's/^num_shards *= *\([0-9]*\)/\1/p' tests/cluster/cluster.toml)
work=$(mktemp -d /tmp/lodestar-cluster.XXXXXX)
t0=$SECONDS
log() { echo "[cluster +$((SECONDS - t0))s] $*"; }
fail() { echo "[cluster] FAILED: $*" >&2; exit 1; }

cleanup() {
    local status=$?
    touch "$work/stop"
    if [ "$status" -ne 0 ]; then
        echo "---- logs (the test failed) ----" >&2
        for host in ctl node1 node2; do
            "${compose[@]}" exec -T "$host" bash -c 'tail -n 40 /var/log/slurm/*.log' >&2 2>/dev/null || true
        done
        "${compose[@]}" logs --tail 20 >&2 2>/dev/null || true
        cat "$work/watch.log" >&2 2>/dev/null || true
    fi
    "${compose[@]}" down -v -t 1 >/dev/null 2>&1 || true
    rm -rf "$work"
}
trap cleanup EXIT

# ---- images: the hosts' image (Slurm, munge, moto; CI builds it beside the compiles), then the
# host's binary and the cluster's configs on top
hosts=$(bash tests/cluster/hosts-image.sh)
ctx=$work/context
mkdir -p "$ctx"
cp tests/cluster/{Dockerfile,entrypoint.sh,slurm.conf,cluster.toml} "$ctx/"
cp -r pipeline/slurm "$ctx/slurm"
cp "$binary" "$ctx/lodestar"
docker build -q --build-arg HOSTS="$hosts" -t lodestar-cluster:test "$ctx" >/dev/null
# The host's S3 client (boto3) is the image's own moto install.
cid=$(docker create "$hosts")
docker cp -q "$cid:/opt/moto" "$work/moto"
docker rm "$cid" >/dev/null
log "images built"

# ---- the cluster
"${compose[@]}" up -d >/dev/null 2>&1
on() { local host=$1; shift; "${compose[@]}" exec -T "$host" "$@"; }
as_user() { on ctl runuser -u lodestar -- bash -c "cd /work && $1"; }
wait_until() { # SECONDS WHAT CMD...
    local secs=$1 what=$2; shift 2
    local end=$((SECONDS + secs))
    until "$@" >/dev/null 2>&1; do
        [ $SECONDS -lt $end ] || fail "timeout (${secs} s) waiting for $what"
        sleep 1
    done
}
both_idle() { [ "$(on ctl sinfo -h -N -o '%N %T' | grep -c ' idle$')" = 2 ]; }
wait_until 90 "two idle compute hosts" both_idle
port=$("${compose[@]}" port s3 5000 | sed 's/.*://')
endpoint=http://127.0.0.1:$port
curl -sf -X PUT "$endpoint/lodestar" >/dev/null || fail "creating the bucket"
log "cluster up: $(on ctl sinfo -h -N -o '%N %T' | tr '\n' ' ')"

# The host's view of the store (the same credentials the hosts have).
export AWS_ACCESS_KEY_ID=testing AWS_SECRET_ACCESS_KEY=testing-secret-never-printed \
    AWS_REGION=us-east-1 AWS_ENDPOINT=$endpoint AWS_ALLOW_HTTP=true LODESTAR_LOG=warn
# "KEY LASTMODIFIED ETAG" per object under the phase's dataset prefix (boto3 from the image's
# moto install, copied out above).
s3() { PYTHONPATH=$work/moto python3 tests/cluster/s3.py "$@"; }
listing() { s3 list "$prefix/"; }

# ---- the reference: the local engine on the host, same config
"$binary" generate --config tests/cluster/cluster.toml --out "$work/local" --jobs 2 >/dev/null
log "local engine: $(ls "$work/local" | wc -l) files"

submit() { # sets array and manifest: the ids submit.sh printed
    local ids
    ids=$(as_user "/opt/lodestar/slurm/submit.sh /etc/lodestar/cluster.toml s3://lodestar/$prefix $num_shards")
    array=$(sed -n 's/^array \([0-9,]*\) manifest \([0-9]*\)$/\1/p' <<<"$ids")
    manifest=$(sed -n 's/^array \([0-9,]*\) manifest \([0-9]*\)$/\2/p' <<<"$ids")
    [ -n "$array" ] && [ -n "$manifest" ] || fail "submit.sh printed: $ids"
}
running_on_node1() {
    lost=$(on ctl squeue -h -j "$array" -t R -o '%i %N' | awk '$2 == "node1" {print $1}')
    [ -n "$lost" ]
}
node1_down() { on ctl sinfo -h -n node1 -o '%T' | grep -Eq 'down|fail|unk'; }
queue_empty() { [ -z "$(on ctl squeue -h -j "$array,$manifest")" ]; }
# Slurm holds a requeued job back for about two minutes (its BeginTime is set ahead, the reason
# squeue shows); the test lets the lost task start at once so both losses fit CI's time.
start_requeued_now() {
    requeued() { [ "$(on ctl squeue -h -j "$lost" -o '%T')" = PENDING ]; }
    wait_until 60 "task $lost requeued" requeued
    local reason
    reason=$(on ctl squeue -h -j "$lost" -o '%r')
    on ctl scontrol update JobId="$lost" StartTime=now >/dev/null 2>&1 || true
    log "$prefix: task $lost requeued (pending: $reason); released to start now"
}

# A watcher opens every shard object of the phase the moment it is listed: none may be partial.
start_watcher() {
    rm -f "$work/stop"
    : >"$work/watch.log"
    (
        seen=" "
        while [ ! -e "$work/stop" ]; do
            for key in $(listing 2>/dev/null | awk '{print $1}' | grep '\.mcap$' || true); do
                case "$seen" in *" $key "*) continue ;; esac
                if "$binary" shards inspect "s3://lodestar/$key" >/dev/null 2>"$work/inspect.err"; then
                    echo "whole $key" >>"$work/watch.log"
                else
                    echo "PARTIAL $key: $(cat "$work/inspect.err")" >>"$work/watch.log"
                fi
                seen="$seen$key "
            done
            sleep 0.3
        done
    ) &
    watcher=$!
}

# Submits the phase's array and waits until node1 runs one of its tasks, well inside it.
submit_and_catch_node1() {
    start_watcher
    submit
    log "$prefix: submitted array $array, manifest job $manifest"
    wait_until 120 "a task running on node1" running_on_node1
    running_on_node1 || fail "the task on node1 ended before it could be lost: make the shards longer"
    # A shard takes several seconds (cluster.toml): the loss lands in the middle of one.
    sleep 2
}

# Everything a lost host must not break, once the array and the manifest job are done.
check_array() {
    local jobs mjob mstart last_shard names
    jobs=$(on ctl scontrol -o show job "$array")
    [ "$(grep -c 'JobState=COMPLETED' <<<"$jobs")" = "$num_shards" ] || fail "$prefix: not every task completed: $jobs"
    grep -q 'Restarts=[1-9]' <<<"$jobs" || fail "$prefix: no task was requeued: $jobs"
    grep 'Restarts=[1-9]' <<<"$jobs" | grep -q 'NodeList=node2' || fail "$prefix: the requeued task did not end on node2"
    mjob=$(on ctl scontrol -o show job "$manifest")
    grep -q 'JobState=COMPLETED' <<<"$mjob" || fail "$prefix: manifest job: $mjob"
    log "$prefix: every task COMPLETED; requeued: $(grep -o 'JobId=[0-9]* ArrayJobId=[0-9]* ArrayTaskId=[0-9]*' <<<"$(grep 'Restarts=[1-9]' <<<"$jobs")" | tr '\n' ' ')"
    # The manifest job started after the last shard was committed (S3's LastModified, UTC; the
    # containers' clocks are the host's, also UTC).
    mstart=$(sed -n 's/.* StartTime=\([^ ]*\) .*/\1/p' <<<"$mjob")
    last_shard=$(listing | awk '$1 ~ /\.mcap$/ {print $2}' | sort | tail -n1)
    python3 - "$mstart" "$last_shard" <<'PY' || fail "$prefix: the manifest job started ($mstart) before the last shard was committed ($last_shard)"
import sys, datetime as d
start = d.datetime.fromisoformat(sys.argv[1]).replace(tzinfo=d.timezone.utc)
last = d.datetime.fromisoformat(sys.argv[2])
sys.exit(0 if start >= last.replace(microsecond=0) else 1)
PY
    log "$prefix: manifest job started $mstart, last shard committed $last_shard"
    on ctl lodestar shards verify "s3://lodestar/$prefix" | tail -n1 | grep -q "^$num_shards of $num_shards shards good" \
        || fail "$prefix: shards verify"
    # Byte-identical to the local engine, and nothing else under the prefix.
    names=$(listing | awk '{print $1}' | sed "s|^$prefix/||" | sort)
    [ "$names" = "$(ls "$work/local" | sort)" ] || fail "$prefix: the store holds other names than the local dataset: $names"
    for name in $names; do
        s3 get "$prefix/$name" "$work/object"
        cmp -s "$work/object" "$work/local/$name" || fail "$prefix: $name differs from the local engine's"
    done
    log "$prefix: $(wc -w <<<"$names") objects byte-identical to the local engine's"
    touch "$work/stop"
    wait "$watcher" || true
    grep -q PARTIAL "$work/watch.log" && fail "$prefix: a partial object was visible: $(grep PARTIAL "$work/watch.log")"
    [ "$(grep -c '^whole' "$work/watch.log")" = "$num_shards" ] || fail "$prefix: the watcher saw $(grep -c '^whole' "$work/watch.log") shards"
    log "$prefix: the watcher opened every shard as it appeared: all whole"
}

# With node1 back, a second array over the same destination completes and changes nothing.
second_array_is_a_no_op() {
    local before=$1 jobs
    submit
    wait_until 300 "the second array" queue_empty
    jobs=$(on ctl scontrol -o show job "$array"; on ctl scontrol -o show job "$manifest")
    [ "$(grep -c 'JobState=COMPLETED' <<<"$jobs")" = $((num_shards + 1)) ] || fail "$prefix: second array: $jobs"
    [ "$(listing)" = "$before" ] || fail "$prefix: the second array changed the store: $(diff <(echo "$before") <(listing))"
    log "$prefix: second array: every task completed and no object changed"
}

node1=$("${compose[@]}" ps -q node1)

# ---- 1. a host dies: kill node1 while it runs a task
prefix=cluster
submit_and_catch_node1
docker kill "$node1" >/dev/null
log "$prefix: killed node1 while it ran task $lost"
wait_until 90 "node1 marked down" node1_down
log "$prefix: node1 is $(on ctl sinfo -h -n node1 -o '%T')"
start_requeued_now
wait_until 600 "the array and the manifest job to finish" queue_empty
log "$prefix: queue empty"
check_array
before=$(listing)
docker start "$node1" >/dev/null
wait_until 120 "node1 back in service" both_idle
log "$prefix: node1 is back"
second_array_is_a_no_op "$before"

# ---- 2. a partition and a store outage: node1 cut off mid-task (its process runs on), and
# the S3 server paused for 8 s while the array goes on
prefix=partition
network=$(docker inspect -f '{{range $name, $_ := .NetworkSettings.Networks}}{{$name}} {{end}}' "$node1" | awk '{print $1}')
submit_and_catch_node1
docker network disconnect "$network" "$node1"
log "$prefix: cut node1 off the network while it ran task $lost"
wait_until 90 "node1 marked down" node1_down
log "$prefix: node1 is $(on ctl sinfo -h -n node1 -o '%T')"
s3_container=$("${compose[@]}" ps -q s3)
docker pause "$s3_container" >/dev/null
log "$prefix: S3 server paused; queue: $(on ctl squeue -h -j "$array" -o '%i %T %N' | tr '\n' ' ')"
sleep 8
docker unpause "$s3_container" >/dev/null
log "$prefix: S3 server back"
start_requeued_now
wait_until 600 "the array and the manifest job to finish" queue_empty
log "$prefix: queue empty"
check_array
# The heal: node1 returns with its old task, which either finishes and loses the create-only put
# or is killed by Slurm; the store must not change either way.
before=$(listing)
docker network connect --alias node1 "$network" "$node1"
wait_until 120 "node1 back in service" both_idle
late_task_gone() { ! on node1 pgrep -f 'lodestar generate'; }
wait_until 120 "node1's late task to end" late_task_gone
[ "$(listing)" = "$before" ] || fail "$prefix: the healed host changed the store: $(diff <(echo "$before") <(listing))"
log "$prefix: node1 healed, its late task ended, no object changed"
second_array_is_a_no_op "$before"

echo "multi-host Slurm over S3: $num_shards shards twice, node1 lost mid-task (killed; cut off with an 8 s store outage) and requeued, byte-identical to the local engine, the healed host's task changed nothing, second arrays no-ops ($((SECONDS - t0)) s)"
