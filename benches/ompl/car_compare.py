#!/usr/bin/env python3
"""Compares the CSVs of `car_tasks run` (lodestar) and `car_harness` (OMPL) on the same car tasks.

The best-known cost of a task is the lowest final cost of any run in any of the CSVs given (the
benchmark's own runs and the long reference runs of every planner); it is written to
REFERENCE.csv beside the first CSV. Failure-aware: a run that did not reach a target within its
budget is slower than every run that did, so medians are over all runs ("miss" where the median
run missed). Per family and overall: the share of runs solved and the median time to a first
path; the share reaching 1.05 x best-known and the median time to it, with the ratio against
OMPL BIT* (BIT*'s median / the planner's: above 1 is faster; "≥" where BIT*'s median missed,
taking the budget as its time).

usage: car_compare.py BUDGET_SECONDS RESULTS.csv [RESULTS.csv ...] [--reference-only LONG.csv ...]
"""

import csv
import math
import os
import sys
from collections import defaultdict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare import median  # noqa: E402  (the same failure-aware median as the 2-D comparison)

BASELINE = "ompl_bitstar"
EPS = 0.05


def history(row):
    return [tuple(map(float, h.split(":"))) for h in row["history"].split(";") if h]


def main(argv):
    budget = float(argv[0])
    paths, reference_only, into = [], [], None
    for a in argv[1:]:
        if a == "--reference-only":
            into = reference_only
            continue
        (into if into is not None else paths).append(a)
    rows, long_rows = [], []
    for p in paths:
        with open(p) as f:
            rows.extend(csv.DictReader(f))
    for p in reference_only:
        with open(p) as f:
            long_rows.extend(csv.DictReader(f))
    best = {}
    for r in rows + long_rows:
        if r["final_cost"]:
            t = int(r["task"])
            best[t] = min(best.get(t, math.inf), float(r["final_cost"]))
    ref = os.path.join(os.path.dirname(paths[0]), "reference.csv")
    with open(ref, "w") as f:
        f.write("task,best_known\n")
        for t in sorted(best):
            f.write(f"{t},{best[t]:.6f}\n")

    def times(run):
        t = int(run["task"])
        h = history(run)
        first = h[0][0] if h else math.inf
        target = (1 + EPS) * best.get(t, math.inf)
        reach = next((s for s, c in h if c <= target + 1e-9), math.inf)
        reach = reach if reach <= budget else math.inf
        first = first if first <= budget else math.inf
        return first, reach

    by = defaultdict(list)
    for r in rows:
        by[(r["planner"], r["family"])].append(r)
        by[(r["planner"], "all")].append(r)
    planners = sorted({r["planner"] for r in rows}, key=lambda p: (p != BASELINE, p))
    families = sorted({r["family"] for r in rows}) + ["all"]
    print(f"Best-known costs: {len(best)} tasks, from {len(rows)} runs and {len(long_rows)} reference runs "
          f"({ref}). Budget {budget:g} s; target {1 + EPS:.2f} x best-known.\n")
    print("| family | planner | runs | solved | first path (ms) | reached 1.05 | time to 1.05 (ms) | ×BIT* |")
    print("|---|---|---|---|---|---|---|---|")
    for fam in families:
        base = median([times(r)[1] for r in by[(BASELINE, fam)]])
        for p in planners:
            runs = by[(p, fam)]
            if not runs:
                continue
            ts = [times(r) for r in runs]
            solved = sum(1 for f, _ in ts if math.isfinite(f)) / len(ts)
            reached = sum(1 for _, x in ts if math.isfinite(x)) / len(ts)
            first = median([f for f, _ in ts])
            reach = median([x for _, x in ts])
            ms = lambda v: "miss" if math.isinf(v) else f"{1e3 * v:.1f}"
            if p == BASELINE:
                ratio = "1"
            elif math.isinf(reach):
                ratio = "—"
            elif math.isinf(base):
                ratio = f"≥{budget / reach:.0f}"
            else:
                ratio = f"{base / reach:.1f}"
            print(f"| {fam} | {p} | {len(ts)} | {100 * solved:.0f}% | {ms(first)} | {100 * reached:.0f}% | {ms(reach)} | {ratio} |")


if __name__ == "__main__":
    main(sys.argv[1:])
