#!/usr/bin/env bash
# OMPL 1.5 (Debian's libompl-dev) and lodestar side by side on the same tasks, in one run, on one
# core each (the two run one after the other, single-threaded).
#
#   bash benches/ompl/run.sh [MAPS_PER_FAMILY=5] [TASKS_PER_MAP=2] [RUNS=3] [BUDGET_SECONDS=1]
#
# Installs libompl-dev if it is missing, builds the C++ harness and lodestar's `planning_tasks`
# example, writes the tasks (seeded maps of the five families, exact optimum c* per task), runs
# OMPL RRT* and Informed RRT* and lodestar RRT*, Informed RRT* and heuristic Informed RRT* with
# the ground-truth region, then prints per-family ratios (benches/ompl/compare.py). Everything
# lands in target/ompl-bench/.
set -euo pipefail
cd "$(dirname "$0")/../.."
maps=${1:-5} tasks_per_map=${2:-2} runs=${3:-3} budget=${4:-1}
out=target/ompl-bench
mkdir -p "$out"

if ! [ -e /usr/include/ompl-1.5/ompl/geometric/planners/rrt/InformedRRTstar.h ]; then
    echo "== installing libompl-dev"
    sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends libompl-dev g++ >/dev/null
fi
echo "== building the OMPL harness and lodestar's planning_tasks"
g++ -O2 -std=c++17 -I/usr/include/ompl-1.5 -I/usr/include/eigen3 benches/ompl/harness.cpp -o "$out/harness" -lompl
cargo build --release -q -p lodestar-planner --example planning_tasks
tasks_bin=target/release/examples/planning_tasks

"$tasks_bin" write "$out/tasks.txt" --maps-per-family "$maps" --tasks-per-map "$tasks_per_map"
echo "== OMPL: $(grep -c '^task ' "$out/tasks.txt") tasks x $runs runs x 2 planners, budget ${budget}s"
"$out/harness" "$out/tasks.txt" "$runs" "$budget" > "$out/ompl.csv"
echo "== lodestar: the same tasks and runs, 3 planners"
"$tasks_bin" run "$out/tasks.txt" --runs "$runs" --budget "$budget" > "$out/lodestar.csv"
python3 benches/ompl/compare.py "$out/ompl.csv" "$out/lodestar.csv" | tee "$out/report.md"
