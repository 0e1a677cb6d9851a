#!/usr/bin/env bash
# Car planning, OMPL 1.5 (Debian's libompl-dev) and lodestar side by side on the same tasks, in
# one run, one core each (the planners run one after the other, single-threaded).
#
#   bash benches/ompl/car.sh [MAPS_PER_FAMILY=2] [TASKS_PER_MAP=1] [RUNS=3] [BUDGET_SECONDS=1] [LONG_SECONDS=5]
#
# A 4×2-cell footprint (centred), Reeds–Shepp steering, turning radius 8 cells, motions checked
# every 0.5 cells, on seeded 201² maps of the five families with start and goal ≥ 100 cells apart.
# The best-known cost of each task (the reference procedure): the best final cost of every run
# here and of LONG_SECONDS runs of OMPL BIT* and RRT* and lodestar's hybrid-informed and
# informed RRT*, 2 seeds each; written to target/car-bench/reference.csv. Then the failure-aware
# table of benches/ompl/car_compare.py (success@1.05 within the budget, median time, ×BIT*).
set -euo pipefail
cd "$(dirname "$0")/../.."
maps=${1:-2} tasks_per_map=${2:-1} runs=${3:-3} budget=${4:-1} long=${5:-5}
out=target/car-bench
mkdir -p "$out"
if ! [ -e /usr/include/ompl-1.5/ompl/geometric/planners/informedtrees/BITstar.h ]; then
    echo "== installing libompl-dev"
    sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends libompl-dev g++ >/dev/null
fi
echo "== building the OMPL car harness and lodestar's car_tasks"
g++ -O2 -std=c++17 -I/usr/include/ompl-1.5 -I/usr/include/eigen3 benches/ompl/car_harness.cpp -o "$out/car_harness" -lompl
cargo build --release -q -p lodestar-planner --example car_tasks
bin=target/release/examples/car_tasks
"$bin" write "$out/tasks.txt" --maps-per-family "$maps" --tasks-per-map "$tasks_per_map" --min-distance 100
echo "== OMPL: $runs runs x 3 planners, budget ${budget}s"
"$out/car_harness" "$out/tasks.txt" "$runs" "$budget" rrtstar,informed,bitstar > "$out/ompl.csv"
echo "== lodestar: the same tasks and runs, 5 planners"
"$bin" run "$out/tasks.txt" --runs "$runs" --budget "$budget" > "$out/lodestar.csv"
echo "== reference runs: ${long}s, 2 seeds, OMPL BIT* and RRT*, lodestar hybrid-informed and informed RRT*"
"$out/car_harness" "$out/tasks.txt" 2 "$long" bitstar,rrtstar > "$out/ompl-long.csv"
"$bin" run "$out/tasks.txt" --runs 2 --budget "$long" --planners hybrid-informed,informed-rrt-star > "$out/lodestar-long.csv"
python3 benches/ompl/car_compare.py "$budget" "$out/ompl.csv" "$out/lodestar.csv" \
    --reference-only "$out/ompl-long.csv" "$out/lodestar-long.csv" | tee "$out/report.md"
