"""Markdown table of the validation curve in a run's log.jsonl (for README.md)."""
from __future__ import annotations

import json
import sys


def main(path):
    rows = [json.loads(l) for l in open(path) if '"val"' in l]
    print("| step | hours | px_err train fam. | px_err robot_prim (held out) | side acc train | side acc robot_prim | part swap train | px_err no hint | side acc no hint |")
    print("|---|---|---|---|---|---|---|---|---|")
    hours = {}
    for l in open(path):
        d = json.loads(l)
        if "hours" in d:
            hours[d["step"]] = d["hours"]
    for r in rows:
        v = r["val"]
        t, rp, nh = v["train_families_mean"], v.get("robot_prim", {}), v.get("no_hint_train_families_mean", {})
        print(f"| {r['step']} | {hours.get(r['step'], float('nan')):.2f} | {t['px_err']:.4f} | {rp.get('px_err', float('nan')):.4f} | "
              f"{t['side_acc']:.4f} | {rp.get('side_acc', float('nan')):.4f} | {t['part_swap']:.4f} | "
              f"{nh.get('px_err', float('nan')):.4f} | {nh.get('side_acc', float('nan')):.4f} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/body_corr/log.jsonl")
