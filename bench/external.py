"""Third-party sample pairs: every GarmentCode garment x every robot in shared/data/external,
each dressed by the real command line, `luiviton dress ... --json`, in its own process.

Baseline in the same run, per pair: the same command with `--correspondence nearest` (both
networks replaced by nearest-point projection onto the proxy; its own cache).
Per pair: success (or the typed error and its one-line message; exit code 3 or a traceback
counts as a crash and is reported as such), interpenetration ratio of the written OBJ against the
real character mesh (measured here, independently of the SDK's own metric), mean |edge strain|,
character-fit Chamfer, seconds (garment stages are cached across characters through
--cache-dir, as in production), fallbacks and warnings.

    OMP_NUM_THREADS=2 PYTHONPATH=. .venv/bin/python bench/external.py [--quick]
Writes bench/results/external.json and the outputs under out/external/ (not committed).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from guard import require, write_result  # noqa: E402  (bench/guard.py)

from sdk.geometry import InsideTester  # noqa: E402
from sdk.io import load_character, load_garment  # noqa: E402

EXT = ROOT.parent / "shared" / "data" / "external"
CLI = [sys.executable, "-m", "sdk.cli"]


def run_pair(gp: str, bp: str, out_dir: Path, cache: str, quick: bool,
             corr: str = "auto") -> tuple[int, dict | None, str, float]:
    cmd = CLI + ["dress", gp, bp, "-o", str(out_dir), "--cache-dir", cache, "--json", "--quiet",
                 "--correspondence", corr]
    if quick:
        cmd += ["--quality", "draft", "--frames", "20", "--static-frames", "8"]
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    dt = time.perf_counter() - t
    try:
        manifest = json.loads(r.stdout)
    except json.JSONDecodeError:
        manifest = None
    return r.returncode, manifest, r.stderr, dt


def dress_once(gp, bp, out_dir, cache, quick, tester, corr) -> dict:
    """One `luiviton dress` run; the interpenetration is re-measured on the written OBJ."""
    code, man, err, dt = run_pair(gp, bp, out_dir, cache, quick, corr)
    row = dict(exit_code=code, seconds=dt)
    if code == 0 and man and man.get("ok"):
        # independent check on the file a user gets, in the character's own frame
        dressed = load_garment(man["outputs"]["obj"])
        m = man["metrics"]
        row.update(ok=True, interpenetration=float(tester(dressed.vertices).mean()),
                   interpenetration_sdk=m["interpenetration_ratio"],
                   mean_abs_strain=m[f"{Path(gp).stem}.mean_abs_strain"],
                   character_fit_chamfer=m.get("character_fit_chamfer"),
                   stage_s=man.get("timings_s"), cache=man.get("cache"),
                   fallbacks=man.get("fallbacks"), warnings=man.get("warnings"),
                   preview=man["outputs"].get("preview"))
    elif man and not man.get("ok", True):
        row.update(ok=False, error=man["error"], message=man["message"], crashed=code == 3)
    else:
        row.update(ok=False, error="crash", message=err.strip().splitlines()[-1] if err.strip() else f"exit {code}",
                   crashed=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="draft quality, fewer frames")
    ap.add_argument("--no-baseline", action="store_true", help="skip the nearest-point baseline runs")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "external.json"))
    a = ap.parse_args(argv)
    garments = sorted(glob.glob(str(EXT / "garments" / "*.obj")))
    bodies = sorted(glob.glob(str(EXT / "bodies" / "*.obj")))
    require(garments and bodies, "external", f"no third-party garments/bodies (*.obj) under {EXT}")
    rows = []
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as base_cache:
        for bp in bodies:
            ch = load_character(bp)
            tester = InsideTester.build(ch.vertices, ch.faces)
            for gp in garments:
                row = dict(garment=Path(gp).stem, character=Path(bp).stem)
                name = f"{row['garment']}__{row['character']}"
                row.update(dress_once(gp, bp, ROOT / "out" / "external" / name, cache, a.quick, tester, "auto"))
                if not a.no_baseline:
                    b = dress_once(gp, bp, ROOT / "out" / "external_baseline" / name, base_cache, a.quick, tester,
                                   "nearest")
                    row["baseline_nearest_point"] = {k: b.get(k) for k in ("ok", "interpenetration", "mean_abs_strain",
                                                                           "seconds", "error", "message")}
                rows.append(row)
                print(json.dumps({k: row.get(k) for k in ("garment", "character", "ok", "seconds", "interpenetration",
                                                          "error")}), flush=True)
    print(f"\n{'garment':26s} {'character':36s} {'ok':>3s} {'interpen.':>10s} {'strain':>7s} {'fit CD':>9s} "
          f"{'s':>6s} | {'baseline: interpen.':>19s} {'strain':>7s}")
    for r in rows:
        b = r.get("baseline_nearest_point") or {}
        base = (f"{b['interpenetration']:19.4f} {b['mean_abs_strain']:7.3f}" if b.get("ok") else
                f"{'failed' if b else '-':>19s}")
        if r["ok"]:
            print(f"{r['garment']:26s} {r['character']:36s} {'yes':>3s} {r['interpenetration']:10.4f} "
                  f"{r['mean_abs_strain']:7.3f} {r['character_fit_chamfer'] or float('nan'):9.2e} "
                  f"{r['seconds']:6.1f} | {base}")
        else:
            print(f"{r['garment']:26s} {r['character']:36s} {'no':>3s}  {r['error']}: {r['message'][:60]}")
    write_result(a.out, dict(quick=a.quick, pairs=rows), "external")
    return rows


if __name__ == "__main__":
    main()
