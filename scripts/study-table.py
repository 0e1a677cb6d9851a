#!/usr/bin/env python3
"""The study table of scripts/study.sh: one row per arm, from its evaluation (eval.json) and its
run's metrics.jsonl. Markdown to stdout.

    python3 scripts/study-table.py STUDY_DIR [ARM ...]
"""
import json
import pathlib
import sys


def val_at(metrics: pathlib.Path, step: int):
    """The validation line at `step` and the mean samples/s of the training lines up to it."""
    val, rates = None, []
    for line in metrics.read_text().splitlines():
        m = json.loads(line)
        if m.get("step", 0) > step:
            continue
        if m.get("kind") == "val" and m["step"] == step:
            val = m
        elif m.get("kind") == "train" and "samples_per_s" in m:
            rates.append(m["samples_per_s"])
    return val, (sum(rates) / len(rates) if rates else None)


def speed(s, eps="0.01"):
    """Time and node speedups of `predicted` against the strongest uniform planner, and reach."""
    p = s["rrt_star"]["predicted"]["near_optimal"][eps]
    best = p["strongest_by_seconds"]
    sp = p["speedups"][best]
    return sp["seconds"], sp["nodes"], p["reached_share"], best


def pct(x):
    return "–" if x is None else f"{100 * x:.1f}%"


def main():
    root = pathlib.Path(sys.argv[1])
    arms = sys.argv[2:] or sorted(p.name for p in (root / "eval").iterdir() if (p / "eval.json").is_file())
    print(
        "| arm | step | val IoU / Dice (band) | strict connectivity held-out: repaired / raw | "
        "MovingAI: repaired / raw | IoU held-out / MovingAI | Informed RRT* speedup to 1.01·c*, "
        "time / nodes (reached) held-out | MovingAI | samples/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for arm in arms:
        e = json.loads((root / "eval" / arm / "eval.json").read_text())
        # An arm continued to more steps is evaluated again as ARM-STEPS (e.g. bce-20-1200).
        run = arm.rsplit("-", 1)[0] if arm.count("-") >= 2 and arm.rsplit("-", 1)[1].isdigit() else arm
        val, rate = val_at(root / "checkpoints" / run / "metrics.jsonl", e["step"])
        sets = {s["name"]: s for s in e["sets"]}
        test, unseen = sets.get("test"), sets.get("unseen")

        def conn(s):
            if s is None:
                return "–"
            c = s["connectivity"]
            return f"{pct(c['predicted']['strict'])} / {pct(c['predicted_raw']['strict'])}"

        def rrt(s):
            if s is None or not s.get("rrt_star"):
                return "–"
            t, n, r, _ = speed(s)
            return f"×{t:.2f} / ×{n:.2f} ({pct(r)})"

        iou = " / ".join("–" if s is None else f"{s['iou']:.3f}" for s in (test, unseen))
        vi = "–" if val is None else f"{val['iou']:.3f} / {val['dice']:.3f}"
        print(
            f"| {arm} | {e['step']} | {vi} | {conn(test)} | {conn(unseen)} | {iou} | {rrt(test)} | "
            f"{rrt(unseen)} | {'–' if rate is None else f'{rate:.1f}'} |"
        )


if __name__ == "__main__":
    main()
