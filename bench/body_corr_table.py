"""Print the MODELS.md table of bench/results/body_corr.json (markdown), so the shipped model's
section is refreshed from the measured file rather than typed in.

    python bench/body_corr_table.py [bench/results/body_corr.json]
"""
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["all", "train_families", "held_out_families", "plain", "proportions", "cartoon", "accessories",
         "remesh", "robot_hull", "robot_prim"]


def main(path=None):
    d = json.loads(Path(path or ROOT / "bench" / "results" / "body_corr.json").read_text())
    s = d["summary"]
    print("| subset | MEE before | MEE after (paper filter) | MEE after (relative) | kept (paper / rel.) | MGE before "
          "| MGE after | MGE after (rel.) | swap % before | swap % after | swap % after (rel.) "
          "| baseline MEE bbox / ICP | baseline swap % bbox / ICP |")
    print("|" + "---|" * 13)
    for k in ORDER:
        if k not in s:
            continue
        r = s[k]
        print(f"| {k} | {r['mee_before']:.3f} | {r['mee_after']:.3f} | {r['mee_after_rel']:.3f} | "
              f"{r['kept']:.2f} / {r['kept_rel']:.2f} | {r['mge_before']:.3f} | {r['mge_after']:.3f} | "
              f"{r['mge_after_rel']:.3f} | {100 * r['swap_before']:.1f} | {100 * r['swap_after']:.1f} | "
              f"{100 * r['swap_after_rel']:.1f} | {r['mee_bbox']:.3f} / {r['mee_icp']:.3f} | "
              f"{100 * r['swap_bbox']:.1f} / {100 * r['swap_icp']:.1f} |")
    p = d["swap_pooled"]
    print(f"\npooled swap (vertices): before {100 * p['before']:.1f} %, after {100 * p['after']:.1f} %, "
          f"relative {100 * p['after_rel']:.1f} %, baselines {100 * p['bbox']:.1f} % / {100 * p['icp']:.1f} %")
    t = d["timing_20k"]
    print(f"20k character: {t}")
    print(f"robots: {d['robots']}" if not isinstance(d["robots"], list) else
          "robots: " + "; ".join(f"{r.get('name')}: {r.get('part_plausible', r)}" for r in d["robots"]))


if __name__ == "__main__":
    main(*sys.argv[1:])
