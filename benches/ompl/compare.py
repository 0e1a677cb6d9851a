#!/usr/bin/env python3
"""Compares the CSVs of `planning_tasks run` (lodestar) and `harness` (OMPL) on the same tasks.

Failure-aware: a run that missed a target within the budget is slower than every run that
reached it, so medians are over all runs ("miss" where the median run missed). Per family and
overall: the share of runs reaching 1.05 c* and 1.01 c*, the median time and nodes to each, and
each planner's ratio against OMPL RRT* (OMPL's median time / the planner's: above 1 is faster).

usage: compare.py RESULTS.csv [RESULTS.csv ...]
"""

import csv
import math
import sys
from collections import defaultdict

BASELINE = "ompl_rrtstar"


def median(values):
    v = sorted(values)
    if not v:
        return math.inf
    mid = (len(v) - 1) / 2
    lo, hi = v[math.floor(mid)], v[math.ceil(mid)]
    return lo if lo == hi else (lo + hi) / 2  # inf + finite stays inf: a median on a miss


def fmt_ms(v):
    return "miss" if math.isinf(v) else f"{1e3 * v:.2f}"


def fmt_n(v):
    return "miss" if math.isinf(v) else f"{v:.0f}"


def main(paths):
    rows = []
    for p in paths:
        with open(p) as f:
            rows.extend(csv.DictReader(f))
    by = defaultdict(list)
    for r in rows:
        by[(r["planner"], r["family"])].append(r)
        by[(r["planner"], "all")].append(r)
    planners = sorted({r["planner"] for r in rows}, key=lambda p: (p != BASELINE, p))
    families = sorted({r["family"] for r in rows}) + ["all"]

    def stats(runs, col, nodes_col):
        t = [float(r[col]) if r[col] else math.inf for r in runs]
        n = [float(r[nodes_col]) if r[nodes_col] else math.inf for r in runs]
        reached = sum(1 for x in t if math.isfinite(x)) / len(t)
        return reached, median(t), median(n)

    print("| family | planner | runs | reached 1.05 | time to 1.05 (ms) | nodes | ×OMPL | "
          "reached 1.01 | time to 1.01 (ms) | nodes | ×OMPL |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    verdict = {}
    for fam in families:
        base = {k: stats(by[(BASELINE, fam)], *k) for k in [("t105_s", "nodes105"), ("t101_s", "nodes101")]}
        for p in planners:
            runs = by[(p, fam)]
            if not runs:
                continue
            cells = []
            for k in [("t105_s", "nodes105"), ("t101_s", "nodes101")]:
                reached, t, n = stats(runs, *k)
                b = base[k][1]
                ratio = (b / t) if math.isfinite(t) and t > 0 else 0.0
                ratio_s = "–" if math.isinf(b) and math.isinf(t) else ("∞" if math.isinf(b) else f"{ratio:.2f}")
                cells += [f"{100 * reached:.0f}%", fmt_ms(t), fmt_n(n), ratio_s]
                if fam == "all" and k[0] == "t101_s":
                    verdict[p] = (t, b)
            print(f"| {fam} | {p} | {len(runs)} | " + " | ".join(cells) + " |")
    print()
    for p, (t, b) in verdict.items():
        if p == BASELINE:
            continue
        print(f"{p} vs {BASELINE}, median time to 1.01 c*: {fmt_ms(t)} ms vs {fmt_ms(b)} ms: "
              + ("faster" if t < b else "NOT faster"))


if __name__ == "__main__":
    main(sys.argv[1:])
