#!/usr/bin/env bash
# Writes crates/planner/tests/data/ompl_steering.csv: OMPL 1.5's Dubins and Reeds–Shepp lengths
# for 2,000 seeded random pose pairs (positions in a 60-cell box, any heading, radii 1–16, plus
# near-degenerate pairs), the reference of tests/planners.rs's steering test. Installs
# libompl-dev if it is missing.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=target/ompl-bench
mkdir -p "$out"
if ! [ -e /usr/include/ompl-1.5/ompl/base/spaces/ReedsSheppStateSpace.h ]; then
    sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends libompl-dev g++ >/dev/null
fi
g++ -O2 -std=c++17 -I/usr/include/ompl-1.5 -I/usr/include/eigen3 benches/ompl/steering.cpp -o "$out/steering" -lompl
python3 - <<'PY' | "$out/steering" > crates/planner/tests/data/ompl_steering.csv
import math, random
rng = random.Random(29)
for i in range(2000):
    r = rng.choice([1.0, 2.5, 8.0, 8.0, 16.0])
    x1, y1 = rng.uniform(0, 60), rng.uniform(0, 60)
    if i % 10 == 0:  # near-degenerate: close positions, close or opposite headings
        x2, y2 = x1 + rng.uniform(-0.5, 0.5), y1 + rng.uniform(-0.5, 0.5)
    else:
        x2, y2 = rng.uniform(0, 60), rng.uniform(0, 60)
    t1 = rng.uniform(-math.pi, math.pi)
    t2 = t1 + rng.choice([0.0, math.pi, rng.uniform(-math.pi, math.pi)]) if i % 10 == 0 else rng.uniform(-math.pi, math.pi)
    print(x1, y1, t1, x2, y2, t2, r)
PY
echo "wrote crates/planner/tests/data/ompl_steering.csv ($(($(wc -l < crates/planner/tests/data/ompl_steering.csv) - 1)) pairs)"
