"""Realistic corpus: 44 garment x character pairs as studios have them (bench/realistic_corpus),
each dressed by the real command line (`luiviton dress ... --json`) in its own process, judged
on what a viewer sees.

Variants in the same run, per pair (--variants):
  ours     this checkout, networks on;
  nearest  this checkout, `--correspondence nearest` (both networks replaced by nearest-point
           projection onto the proxy: the simplest alternative);
  start    the issue's starting point: main at commit ac0a636 in a git worktree (--start-tree,
           made with `git worktree add /tmp/base11 ac0a636` when missing).
Every variant is measured here on the OBJ it wrote, the same way (independently of the SDK's
own manifest metrics, which the starting point does not have): interpenetration and
clipping_faces / poke-through against the character (sdk.metrics), mean / p95 |edge strain|
against the rest garment without box-mesh seam bridges, `slid` from landmarks (the anchor's
height relative to the pelvis / neck of the body the garment was made on vs. the character's,
in character heights, on the worse of the anchor's left and right halves), and facing (the garment's front on the character's front).
success = finite, topology kept, clipping_faces <= 0.5 %, poke-through <= 5 mm, mean strain <=
5 %, slid <= 0.05, facing right.

    OMP_NUM_THREADS=1 PYTHONPATH=. nice .venv/bin/python bench/realistic.py [--only d_tshirt,gr3]
        [--jobs 2] [--variants ours,nearest,start] [--quick] [--generate-only] [--rejudge] [--sizing torso]
--rejudge re-measures every stored drape with this tree's judge (no dressing; `judged_by` in the
JSON names the commit), so a change of the metrics never leaves variants measured by different code.
Every row records the fingerprint of the pair's garment and character files; stored rows measured on
another corpus are re-run by --skip-done and warned of otherwise.
Generated meshes are cached under bench/realistic_corpus/cache/ (ignored by git); outputs go to
out/realistic/<variant>/<pair>/. Results merge into bench/results/realistic.json (rows of pairs
not run keep their last values), plus the contact sheets bench/results/realistic_sheet.png (ours) and realistic_sheet_start.png.
Exits non-zero when the corpus cannot be generated or no pair ran.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from bench.guard import bad_summary_fields  # noqa: E402
from bench.realistic_corpus.corpus import PAIRS, SIZINGS, materialise  # noqa: E402

CACHE = ROOT / "bench" / "realistic_corpus" / "cache"
OUT = ROOT / "out" / "realistic"
RESULTS = ROOT / "bench" / "results" / "realistic.json"
START_COMMIT = "ac0a636"
LIMITS = dict(clipping_faces=0.005, poke_mm=5.0, strain=0.05, slid=0.05)
QUICK = ["--quality", "draft", "--frames", "20", "--static-frames", "8"]


def judge(meta: dict, out_obj: str, tester, sdk_metrics: dict | None = None) -> dict:
    """Viewer-level measures of one written drape (character frame, metres). Clipping and
    poke-through come from the SDK's manifest when it has them (same functions, same meshes:
    the corpus characters are metres, y-up), else are measured here (the starting point)."""
    from sdk import metrics as M
    from sdk.io import load_character, load_garment

    a = meta["arrays"]
    g = load_garment(out_obj)
    V = np.asarray(g.vertices, np.float64)
    ch = load_character(meta["character_obj"])
    topo = V.shape == a["rest"].shape and np.array_equal(np.asarray(g.faces), a["faces"])
    if not topo or not np.all(np.isfinite(V)):
        return dict(finite=bool(np.all(np.isfinite(V))), topology=bool(topo))
    F = a["faces"]
    E = np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    st = M.strain_stats(V, a["rest"], E, exclude=M.seam_bridge_edges(a["rest"], F, E))
    sm = sdk_metrics or {}
    if "clipping_faces" in sm:
        clip, poke = sm["clipping_faces"], {"count": sm["poke_through_count"], "max_depth_mm": sm["poke_through_max_mm"]}
    else:
        clip, poke = M.clipping_faces(V, F, tester), M.poke_through(V, F, ch.vertices, tester)
    # slid: the anchor's height above its landmark on the garment's own body, carried to the
    # character (scaled with the garment), against where it ended
    ref_g, ref_c = ((meta["garment_pelvis_y"], meta["character_pelvis_y"]) if meta["bottom"]
                    else (meta["garment_neck_y"], meta["character_neck_y"]))
    # (on the worse side: off one shoulder is as visible as off both)
    anc = a["anchor"]
    expected = ref_c + (a["rest"][anc, 1] - ref_g)
    slid = M.worse_side_mean(expected - V[anc, 1], a["rest"][anc, 0]) / meta["character_height"]
    front, f = a["front"], np.asarray(meta["facing"])
    d = V[front].mean(0) - V[~front].mean(0)
    facing = float(d[[0, 2]] @ f[[0, 2]] / max(np.linalg.norm(d[[0, 2]]), 1e-9))
    return dict(finite=True, topology=True, interpenetration=float(tester(V).mean()),
                clipping_faces=clip, poke_count=poke["count"], poke_mm=poke["max_depth_mm"],
                strain_mean=st["mean_abs"], strain_p95=st["p95_abs"], slid=slid, facing_cos=facing)


def success(m: dict) -> bool:
    return bool(m.get("ok") and m.get("finite") and m.get("topology")
                and m["clipping_faces"] <= LIMITS["clipping_faces"] and m["poke_mm"] <= LIMITS["poke_mm"]
                and m["strain_mean"] <= LIMITS["strain"] and m["slid"] <= LIMITS["slid"] and m["facing_cos"] > 0)


def dress(variant: str, meta: dict, start_tree: Path, full: bool, frames: int | None = None,
          static_frames: int | None = None) -> dict:
    """``frames`` / ``static_frames``: for ours / nearest instead of the product defaults."""
    name = Path(meta["garment_obj"]).parent.name
    out = OUT / variant / name
    tree = start_tree if variant == "start" else ROOT
    cmd = [sys.executable, "-m", "sdk.cli", "dress", meta["garment_obj"], meta["character_obj"], "-o", str(out),
           "--cache-dir", str(OUT / f"cache-{variant}"), "--json", "--quiet", "--format", "obj",
           "--correspondence", "nearest" if variant == "nearest" else "auto"] + ([] if full else QUICK) \
        + (["--frames", str(frames)] if frames is not None and variant != "start" else []) \
        + (["--static-frames", str(static_frames)] if static_frames is not None and variant != "start" else [])
    env = dict(os.environ, PYTHONPATH=str(tree))
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env)
    row = dict(seconds=round(time.perf_counter() - t, 1), exit_code=r.returncode)
    try:
        man = json.loads(r.stdout)
    except json.JSONDecodeError:
        man = None
    if r.returncode == 0 and man and man.get("ok"):
        row.update(ok=True, obj=man["outputs"]["obj"], preview=man["outputs"].get("preview"),
                   warnings=man.get("warnings"), fallbacks=man.get("fallbacks"),
                   sdk_metrics={k: v for k, v in man["metrics"].items() if "." not in k})
    elif man and not man.get("ok", True):
        row.update(ok=False, error=man.get("error"), message=man.get("message"))
    else:
        tail = r.stderr.strip().splitlines()
        row.update(ok=False, error="crash", message=tail[-1] if tail else f"exit {r.returncode}")
    return row


def run_pair(pair, meta, variants, start_tree, full, frames: int | None = None,
             static_frames: int | None = None) -> dict:
    from sdk.geometry import InsideTester
    from sdk.io import load_character

    ch = load_character(meta["character_obj"])
    tester = InsideTester.build(ch.vertices, ch.faces)
    row = dict(pair=pair.name, garment=pair.garment, character=pair.character, size=pair.size,
               kind=meta["garment_spec"]["kind"], source=meta["garment_spec"]["source"], yaw_deg=meta["yaw_deg"],
               n_vertices=int(len(meta["arrays"]["rest"])))
    for v in variants:
        r = dress(v, meta, start_tree, full, frames, static_frames)
        if r["ok"]:
            r.update(judge(meta, r["obj"], tester, r.get("sdk_metrics")))
        r["success"] = success(r)
        r["corpus"] = meta["fingerprint"]
        row[v] = r
    print(json.dumps({"pair": pair.name, **{v: (row[v]["success"], row[v].get("error")) for v in variants}}), flush=True)
    return row


def ensure_start_tree(path: Path) -> Path:
    if not (path / "sdk" / "cli.py").exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(path), START_COMMIT], cwd=ROOT, check=True)
    for m in ("garment_corr.onnx", "body_corr.onnx", "proxy_body.npz"):   # untracked model files travel along
        src, dst = ROOT / "sdk" / "models" / m, path / "sdk" / "models" / m
        if src.exists() and not dst.exists():
            os.symlink(src, dst)
    return path


def summarise(rows: list, variants: list) -> dict:
    out = {}
    for v in variants:
        rs = [r[v] for r in rows if v in r]
        ok = [r for r in rs if r.get("ok") and r.get("finite")]
        med = (lambda k: float(np.median([r[k] for r in ok])) if ok else None)
        turned = [r[v] for r in rows if v in r and r["yaw_deg"] != 0]
        # the no-penetration of the fit: the proxy fitted inside the garment clips at
        # most as few of its faces as a drape may (SDK manifests from fit_metrics on; older
        # trees do not report it)
        fit = [r["sdk_metrics"]["fit_clipping_faces"] for r in ok
               if (r.get("sdk_metrics") or {}).get("fit_clipping_faces") is not None]
        out[v] = {"cases": len(rs), "success": int(sum(r["success"] for r in rs)),
                  "dressed": len(ok), "success_rate": float(np.mean([r["success"] for r in rs])) if rs else None,
                  "pass_clipping": int(sum(r.get("clipping_faces", 1) <= LIMITS["clipping_faces"] for r in ok)),
                  "pass_poke": int(sum(r.get("poke_mm", 1e9) <= LIMITS["poke_mm"] for r in ok)),
                  "pass_strain": int(sum(r.get("strain_mean", 1) <= LIMITS["strain"] for r in ok)),
                  "pass_slid": int(sum(r.get("slid", 1) <= LIMITS["slid"] for r in ok)),
                  "facing_right_turned": int(sum(r.get("facing_cos", -1) > 0 for r in turned)), "turned": len(turned),
                  # the facing rule: dressed the right way round or refused naming the facing
                  "turned_refused": int(sum(r.get("error") == "CharacterFacingError" for r in turned)),
                  "dressed_backwards": int(sum(r.get("facing_cos", 1) <= 0 for r in ok)),
                  "unturned_refused": int(sum(row[v].get("error") == "CharacterFacingError"
                                              for row in rows if v in row and row["yaw_deg"] == 0)),
                  "median_clipping_faces": med("clipping_faces"), "median_poke_mm": med("poke_mm"),
                  "median_strain_mean": med("strain_mean"), "median_slid": med("slid"),
                  "fit_measured": len(fit), "pass_fit_no_penetration": int(sum(f <= LIMITS["clipping_faces"] for f in fit)),
                  "pass_fit_within_2pct": int(sum(f <= 0.02 for f in fit)),
                  "median_fit_clipping_faces": float(np.median(fit)) if fit else None,
                  "median_seconds": float(np.median([r["seconds"] for r in rs])) if rs else None,
                  # which corpus the rows were measured on (rows before fingerprints: "unknown")
                  "corpus": corpus_fingerprint({r["pair"]: r[v].get("corpus") for r in rows if v in r})}
    return out


def corpus_fingerprint(per_pair: dict) -> str:
    """One fingerprint of the pairs' corpus fingerprints (``pair -> fingerprint or None``)."""
    text = "".join(f"{k}:{per_pair[k] or 'unknown'}\n" for k in sorted(per_pair))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def stale_rows(stored: dict, pair: str, fingerprint: str, running: list) -> list:
    """Variants of ``pair`` whose stored row (not re-run now) was measured on another corpus
    than the one this checkout generates: comparing them with this run's rows is invalid."""
    row = stored.get(pair, {})
    return [v for v in ("ours", "nearest", "start")
            if v in row and v not in running and row[v].get("corpus") != fingerprint]


def _defaults_text() -> str:
    from sdk.pipeline import DressOptions

    o = DressOptions()
    return f"product defaults (standard, {o.frames}+{o.static_frames} frames)"


def contact_sheet(rows: list, variant: str, path: Path, thumb: int = 140) -> None:
    """All pairs' previews, front view (top: the garment as given around the proxy fitted
    inside it; bottom: the dressed character), labelled with the pair and its verdict."""
    from PIL import Image, ImageDraw

    cells = []
    for r in rows:
        p = (r.get(variant) or {}).get("preview")
        im = Image.open(p).convert("RGB") if p and os.path.exists(p) else Image.new("RGB", (3, 2), "grey")
        im = im.crop((0, 0, im.width // 3, im.height))   # the front view of both rows
        im = im.resize((thumb, int(thumb * im.height / im.width)))
        cells.append((r, im))
    if not cells:
        return
    cols = 11
    h = max(im.height for _, im in cells) + 24
    sheet = Image.new("RGB", (cols * thumb, ((len(cells) + cols - 1) // cols) * h), "white")
    d = ImageDraw.Draw(sheet)
    for i, (r, im) in enumerate(cells):
        x, y = (i % cols) * thumb, (i // cols) * h
        sheet.paste(im, (x, y + 24))
        v = r.get(variant) or {}
        tag = ("not run" if not v else "OK" if v.get("success") else
               "x " + (v.get("error") or "fail")[:12] if not v.get("ok") else "x")
        d.text((x + 2, y), f"{i + 1}. {r['garment']}", fill="black")
        d.text((x + 2, y + 11), f"{r['character']} {r['size'] or ''} {tag}", fill="green" if v.get("success") else "red")
    tmp = path.with_suffix(".tmp.png")
    sheet.save(tmp)
    os.replace(tmp, path)


def print_table(rows: list, variants: list) -> None:
    def cell(m):
        if not m:
            return f"{'-':>30s}"
        if not m.get("ok"):
            return f"{(m.get('error') or 'fail')[:30]:>30s}"
        if not m.get("topology"):
            return f"{'topology/finite lost':>30s}"
        return (f"{'Y' if m['success'] else 'n'} {100 * m['clipping_faces']:5.2f} {m['poke_mm']:5.1f} "
                f"{100 * m['strain_mean']:5.1f} {m['slid']:+6.3f} {'f' if m['facing_cos'] > 0 else 'B'}")
    hdr = " ".join(f"{v + ': ok clip% pokemm str% slid f':>30s}" for v in variants)
    print(f"\n{'pair':52s} {hdr}")
    for r in rows:
        print(f"{r['pair']:52s} " + " ".join(cell(r.get(v)) for v in variants))


def sheet_path(out: str, variant: str) -> Path:
    """Contact sheet beside the results file: realistic_sheet.png (ours), realistic_sheet_start.png."""
    p = Path(out)
    return p.with_name(p.stem + "_sheet" + ("" if variant == "ours" else f"_{variant}") + ".png")


def write_results(path: str, new: list, full: bool, notes: dict | None = None):
    """Merge ``new`` rows into the results file (other pairs keep their last rows; a variant
    not run keeps its last result) and rewrite the summary; ``notes``: top-level provenance
    fields to set (e.g. judged_by); returns (rows, variants)."""
    old, prev = {}, {}
    if os.path.exists(path):
        with open(path) as f:
            prev = json.load(f)
        old = {r["pair"]: r for r in prev.get("pairs", [])}
    for r in new:
        old[r["pair"]] = {**old.get(r["pair"], {}), **r}
    order = [p.name for p in PAIRS]
    rows = sorted(old.values(), key=lambda r: order.index(r["pair"]) if r["pair"] in order else 1e9)
    variants = [v for v in ("ours", "nearest", "start") if any(v in r for r in rows)]
    doc = dict(corpus_pairs=len(PAIRS), quality=_defaults_text() if full else "draft, 20+8 frames (--quick)", limits=LIMITS,
               start_commit=START_COMMIT, summary=summarise(rows, variants), pairs=rows)
    for k in ("ours_rerun_note", "judged_by", "levers_under_test"):   # provenance notes survive a merge
        if k in prev:
            doc[k] = prev[k]
    doc.update(notes or {})
    bad = bad_summary_fields(doc["summary"])
    if bad:   # never replace a good result by a broken one (raised into main: exit non-zero)
        raise RuntimeError(f"realistic: summary not finite or empty at {', '.join(bad[:10])}; not writing {path}")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1, default=float)
    os.replace(tmp, path)
    return rows, variants


def rejudge(path: str, pairs: list, body, sizing: str = "height") -> int:
    """Re-measure the stored drapes of ``pairs`` in ``path`` with this tree's judge."""
    from sdk.geometry import InsideTester
    from sdk.io import load_character

    if not os.path.exists(path):
        print(f"--rejudge: no results at {path}", file=sys.stderr)
        return 2
    with open(path) as f:
        stored = {r["pair"]: r for r in json.load(f)["pairs"]}
    new = []
    for p in pairs:
        row = stored.get(p.name)
        if row is None:
            continue
        meta = materialise(p, body, str(ROOT.parent), str(CACHE), sizing)
        ch = load_character(meta["character_obj"])
        tester = InsideTester.build(ch.vertices, ch.faces)
        for v in ("ours", "nearest", "start"):
            r = row.get(v)
            if r and r.get("ok"):
                if not os.path.exists(r["obj"]):
                    raise SystemExit(f"--rejudge: {p.name} {v}: its drape {r['obj']} is gone; dress it again")
                r.update(judge(meta, r["obj"], tester, None))
                r["success"] = success(r)
        new.append(row)
        print(json.dumps({"pair": p.name, **{v: row[v]["success"] for v in ("ours", "nearest", "start") if v in row}}),
              flush=True)
    sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    rows, variants = write_results(path, new, True, notes={"judged_by": sha.strip() or "unknown"})
    for v in ("ours", "start"):   # the sheets' verdicts follow the judge
        if v in variants:
            contact_sheet(rows, v, sheet_path(path, v))
    print_table(rows, variants)
    print("\nsummary:", json.dumps(summarise(rows, variants), indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="", help="comma-separated substrings of pair names")
    ap.add_argument("--jobs", type=int, default=1, help="pairs dressed at once")
    ap.add_argument("--variants", default="ours,nearest,start")
    ap.add_argument("--start-tree", default="/tmp/base11", help=f"git worktree of {START_COMMIT}")
    ap.add_argument("--quick", action="store_true",
                    help="draft quality, 20+8 frames (default: the product's defaults, what a user gets)")
    ap.add_argument("--generate-only", action="store_true", help="build the corpus and stop")
    ap.add_argument("--skip-done", action="store_true", help="skip pair x variant already dressed in --out")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--frames", type=int, default=None,
                    help="transition frames for ours / nearest instead of the product default (a lever under test; "
                         "use its own --out)")
    ap.add_argument("--static-frames", type=int, default=None,
                    help="settling frames for ours / nearest instead of the product default (a lever under test)")
    ap.add_argument("--sizing", choices=SIZINGS, default="height",
                    help="what a size letter is relative to: the wearer's height (the corpus's rule) or its "
                         "pelvis-to-neck length (a lever under test; use its own --out)")
    ap.add_argument("--rejudge", action="store_true",
                    help="re-measure every stored drape (its OBJ) with this tree's metrics, no dressing "
                         "(after a change of the judge, so every variant is measured by the same code)")
    a = ap.parse_args(argv)
    from sdk.body import load_default_body

    body = load_default_body()
    sizing = a.sizing
    keys = [k for k in a.only.split(",") if k]
    # --only also orders the run: pairs matching an earlier key go first
    rank = (lambda p: min([i for i, k in enumerate(keys) if k in p.name] or [len(keys)]))
    pairs = sorted([p for p in PAIRS if not keys or rank(p) < len(keys)], key=rank)
    if not pairs:
        print(f"no pair matches --only {a.only!r}", file=sys.stderr)
        return 2
    if a.rejudge:
        return rejudge(a.out, pairs, body, sizing)
    if a.generate_only:   # any failure here is fatal: the bench never runs on a partial corpus silently
        for p in pairs:
            materialise(p, body, str(ROOT.parent), str(CACHE), sizing)
        print(f"corpus: {len(pairs)} pairs ready under {CACHE}", flush=True)
        return 0
    variants = [v for v in a.variants.split(",") if v]
    start_tree = ensure_start_tree(Path(a.start_tree)) if "start" in variants else Path(a.start_tree)
    done, stored = {}, {}
    if os.path.exists(a.out):
        with open(a.out) as f:
            stored = {r["pair"]: r for r in json.load(f)["pairs"]}
    if a.skip_done:
        done = {p: {v for v in variants if (r.get(v) or {}).get("ok") and r[v].get("corpus")} for p, r in stored.items()}
    lock = threading.Lock()
    new, stale = [], {}
    # a lever under test is recorded with the results (the product defaults otherwise)
    levers = {"levers_under_test": {k: v for k, v in (("frames", a.frames), ("static_frames", a.static_frames),
                                                      ("sizing", None if sizing == "height" else sizing))
                                    if v is not None}}

    def one(p):
        # generated when its turn comes (a failure raises: exit non-zero; rows so far are kept)
        meta = materialise(p, body, str(ROOT.parent), str(CACHE), sizing)
        todo = [v for v in variants if v not in done.get(p.name, set())
                or stored[p.name][v]["corpus"] != meta["fingerprint"]]
        for v in stale_rows(stored, p.name, meta["fingerprint"], todo):
            stale.setdefault(v, []).append(p.name)
        if not todo:
            return None
        r = run_pair(p, meta, todo, start_tree, not a.quick, a.frames, a.static_frames)
        with lock:   # results land as they come: a long run can be read (and committed) midway
            new.append(r)
            rows, vs = write_results(a.out, new, not a.quick, notes=levers)
            for v in ("ours", "start"):
                if v in vs:
                    contact_sheet(rows, v, sheet_path(a.out, v))
        return r

    with ThreadPoolExecutor(max(1, a.jobs)) as ex:
        list(ex.map(one, pairs))
    rows, all_variants = write_results(a.out, new, not a.quick, notes=levers)
    print_table(rows, all_variants)
    print("\nsummary:", json.dumps(summarise(rows, all_variants), indent=1))
    for v, names in stale.items():
        print(f"warning: the stored {v} rows of {len(names)} pairs were measured on another corpus than this "
              f"checkout generates (e.g. {names[0]}): re-run them (--variants {v}) before comparing", file=sys.stderr)
    for v in ("ours", "start"):
        if v in all_variants:
            contact_sheet(rows, v, sheet_path(a.out, v))
    if new and not any(r.get(v, {}).get("ok") for r in new for v in variants):
        print("no pair was dressed", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
