#!/usr/bin/env bash
# Car motion checking, OMPL 1.5's discrete motion validator against lodestar's, on the same 1,024
# short Reeds–Shepp motions of a clutter map, one after the other on one core:
#
#   bash benches/ompl/car_motions.sh [REPEAT=200]
#
# OMPL checks the exact footprint (lodestar's test, in C++) at poses every 0.5 cells; lodestar
# checks a rectangle grown to cover the motion between its poses, so it may refuse a motion OMPL
# accepts, never the other way round.
set -euo pipefail
cd "$(dirname "$0")/../.."
repeat=${1:-200}
out=target/car-bench
mkdir -p "$out"
if ! [ -e /usr/include/ompl-1.5/ompl/base/spaces/ReedsSheppStateSpace.h ]; then
    sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends libompl-dev g++ >/dev/null
fi
g++ -O2 -std=c++17 -I/usr/include/ompl-1.5 -I/usr/include/eigen3 benches/ompl/car_harness.cpp -o "$out/car_harness" -lompl
cargo build --release -q -p lodestar-planner --example car_tasks
target/release/examples/car_tasks write-motions "$out/motions.txt"
"$out/car_harness" "$out/motions.txt" "$repeat" 0 motions
target/release/examples/car_tasks check "$out/motions.txt" --repeat "$repeat"
