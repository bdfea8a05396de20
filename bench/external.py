"""Third-party sample pairs: every GarmentCode garment × every robot in shared/data/external.

Per pair: success (or the typed error and its message), interpenetration ratio of the dressed
garment against the real character mesh, mean |edge strain| against the repaired rest shape,
seconds (garment stages are cached across characters, as in production), fallbacks and
warnings. Baseline in the same run: the garment as given (box mesh, undressed) against the same
character — what a user has before dressing.

    OMP_NUM_THREADS=2 PYTHONPATH=. .venv/bin/python bench/external.py [--quick]
Writes bench/results/external.json and the outputs under out/external/ (not committed).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sdk.errors import LuivitonError  # noqa: E402
from sdk.geometry import InsideTester  # noqa: E402
from sdk.io import load_character, load_garment  # noqa: E402
from sdk.outputs import write_outputs  # noqa: E402
from sdk.pipeline import DressOptions, dress  # noqa: E402

EXT = ROOT.parent / "shared" / "data" / "external"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="draft quality, fewer frames")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "external.json"))
    a = ap.parse_args(argv)
    garments = sorted(glob.glob(str(EXT / "garments" / "*.obj")))
    bodies = sorted(glob.glob(str(EXT / "bodies" / "*.obj")))
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        kw = dict(quality="draft", frames=20, static_frames=8) if a.quick else {}
        opts = DressOptions(cache_dir=cache, quiet=True, **kw)
        for bp in bodies:
            ch = load_character(bp)
            tester = InsideTester.build(ch.vertices, ch.faces)
            for gp in garments:
                g = load_garment(gp)
                row = dict(garment=Path(gp).stem, character=Path(bp).stem,
                           baseline_interpenetration_as_given=float(tester(g.vertices).mean()))
                t = time.perf_counter()
                try:
                    res = dress(g, ch, opts)
                    out = write_outputs(res, str(ROOT / "out" / "external" / f"{row['garment']}__{row['character']}"),
                                        formats=("obj", "glb"))
                    row.update(ok=True, seconds=time.perf_counter() - t,
                               interpenetration=res.metrics["interpenetration_ratio"],
                               mean_abs_strain=res.metrics[f"{g.mesh.name}.mean_abs_strain"],
                               character_fit_chamfer=res.metrics.get("character_fit_chamfer"),
                               stage_s={k: round(v, 2) for k, v in res.log.timings_s.items()},
                               cache=res.log.cache, fallbacks=res.log.fallbacks, warnings=res.log.warnings,
                               preview=out.get("preview"))
                except LuivitonError as e:
                    row.update(ok=False, seconds=time.perf_counter() - t, error=type(e).__name__, message=str(e))
                rows.append(row)
                print(json.dumps({k: row.get(k) for k in ("garment", "character", "ok", "seconds", "interpenetration",
                                                          "error")}), flush=True)
    print(f"\n{'garment':26s} {'character':36s} {'ok':>3s} {'interpen.':>10s} {'as given':>9s} "
          f"{'strain':>7s} {'fit CD':>9s} {'s':>6s}")
    for r in rows:
        if r["ok"]:
            print(f"{r['garment']:26s} {r['character']:36s} {'yes':>3s} {r['interpenetration']:10.4f} "
                  f"{r['baseline_interpenetration_as_given']:9.4f} {r['mean_abs_strain']:7.3f} "
                  f"{r['character_fit_chamfer'] or float('nan'):9.2e} {r['seconds']:6.1f}")
        else:
            print(f"{r['garment']:26s} {r['character']:36s} {'no':>3s}  {r['error']}: {r['message'][:60]}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(dict(quick=a.quick, pairs=rows), f, indent=1, default=float)
    return rows


if __name__ == "__main__":
    main()
