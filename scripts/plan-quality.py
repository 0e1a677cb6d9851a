#!/usr/bin/env python3
"""`lodestar plan` with its default flags, as a user runs it: cost against the exact optimum.

Takes the first task of seeded maps of the five generated families (201x201, `lodestar maps
sample`) and draws seeded start/goal queries (free cells at least a quarter of the diagonal apart)
on the MovingAI maps, runs `lodestar plan --optimum --json` on each with no other flag (the exact
planner), and prints per family: queries, paths found, queries where the exact planner fell back to
Informed RRT*, median / p90 / worst cost ratio, and the median / max time of the planner (a
fallback's includes the exact search before it). Unconnected draws (plan exits 3) are redrawn.

usage: scripts/plan-quality.py [--lodestar target/release/lodestar] [--per-family 10]
       [--movingai ../shared/maps/movingai] [--per-map 3] [--extra-flags "..."]
"""

import argparse
import json
import math
import random
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

FAMILIES = ["rectangles", "disks", "corridors", "rooms", "clutter"]


def family_query(lodestar, family, seed, work):
    """A map of the family and its first task, both as `lodestar maps sample` draws them."""
    png, tasks = work / f"{family}_{seed:02d}.png", work / "tasks.json"
    subprocess.run(
        [lodestar, "maps", "sample", "--family", family, "--seed", str(seed), "--png", str(work / "pic.png"),
         "--map-out", str(png), "--json", str(tasks)],
        check=True, capture_output=True)
    t = json.loads(tasks.read_text())["tasks"][0]
    return png, (t["start"]["x"], t["start"]["y"]), (t["goal"]["x"], t["goal"]["y"])


def free_cells_of_map(path):
    lines = path.read_text().splitlines()
    height = int(lines[1].split()[1])
    width = int(lines[2].split()[1])
    rows = [[ch in ".GS" for ch in line[:width]] for line in lines[4:4 + height]]
    return path, width, height, lambda x, y: rows[y][x]


def queries(width, height, free, rng, n):
    diagonal = math.hypot(width, height)
    out = []
    while len(out) < n * 20 and len(out) < 10_000:
        s = (rng.randrange(width), rng.randrange(height))
        g = (rng.randrange(width), rng.randrange(height))
        if free(*s) and free(*g) and math.dist(s, g) >= diagonal / 4:
            out.append(((s[0] + 0.5, s[1] + 0.5), (g[0] + 0.5, g[1] + 0.5)))
    return out


def plan(lodestar, path, s, g, work, extra):
    out = work / "plan.json"
    r = subprocess.run(
        [lodestar, "plan", "--map", str(path), "--start", f"{s[0]},{s[1]}", "--goal", f"{g[0]},{g[1]}",
         "--optimum", "--json", str(out), *extra],
        capture_output=True, text=True)
    if r.returncode == 3:
        return None  # not connected: redraw
    if r.returncode != 0:
        sys.exit(f"lodestar plan failed ({r.returncode}): {r.stderr}")
    doc = json.loads(out.read_text())
    res = doc["result"]
    return {"cost": res["cost"], "optimum": doc["optimum"], "seconds": res["seconds"],
            "fell_back": doc.get("fell_back") is not None, "planner": doc["planner"]}


def summarise(name, results):
    found = [r for r in results if r["cost"] is not None]
    # A query whose optimum exceeds even --optimum's budget has no ratio.
    ratios = sorted(r["cost"] / r["optimum"] for r in found if r["optimum"] is not None)
    secs = [r["seconds"] for r in results]
    p90 = ratios[min(len(ratios) - 1, int(0.9 * len(ratios)))] if ratios else float("nan")
    fell_back = sum(r["fell_back"] for r in results)
    print(f"| {name} | {len(results)} | {len(found)} | {fell_back} | "
          f"{statistics.median(ratios) if ratios else float('nan'):.4f} | {p90:.4f} | "
          f"{max(ratios) if ratios else float('nan'):.4f} | {1e3 * statistics.median(secs):.2f} | "
          f"{1e3 * max(secs):.2f} |")
    return len(found) == len(results), (statistics.median(ratios) if ratios else math.inf)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lodestar", default="target/release/lodestar")
    ap.add_argument("--per-family", type=int, default=10)
    ap.add_argument("--movingai", default="../shared/maps/movingai")
    ap.add_argument("--per-map", type=int, default=3)
    ap.add_argument("--extra-flags", default="")
    a = ap.parse_args()
    extra = a.extra_flags.split()
    rng = random.Random(2026)
    ok = True
    print("| maps | queries | paths | fell back | median cost/c* | p90 | worst | median ms | max ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for family in FAMILIES:
            results = []
            seed = 0
            while len(results) < a.per_family:
                path, s, g = family_query(a.lodestar, family, seed, work)
                r = plan(a.lodestar, path, s, g, work, extra)
                if r is not None:
                    results.append(r)
                seed += 1
            all_found, median = summarise(family, results)
            ok &= all_found and median <= 1.02
        movingai = Path(a.movingai)
        if movingai.is_dir():
            results = []
            for path in sorted(movingai.glob("*.map")):
                _, w, h, free = free_cells_of_map(path)
                got = 0
                for s, g in queries(w, h, free, rng, a.per_map):
                    r = plan(a.lodestar, path, s, g, work, extra)
                    if r is not None:
                        results.append(r)
                        got += 1
                        if got == a.per_map:
                            break
            all_found, median = summarise("MovingAI", results)
            ok &= all_found and median <= 1.02
    print("\nevery query got a path and every median is within 1.02x: " + ("yes" if ok else "NO"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
