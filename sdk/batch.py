"""Batch jobs: garments × characters from a JSON job file (schemas/job.schema.json)."""
from __future__ import annotations

import json
import os

from . import __version__
from .errors import LuivitonError, OptionsError
from .io.paths import safe_label
from .schemas import validate


def load_job(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            job = json.load(f)
    except FileNotFoundError:
        raise OptionsError(f"{path}: job file not found") from None
    except json.JSONDecodeError as e:
        raise OptionsError(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from None
    except UnicodeDecodeError as e:
        raise OptionsError(f"{path}: a job file must be UTF-8 (invalid byte at offset {e.start})") from None
    except (OSError, RecursionError, ValueError) as e:
        raise OptionsError(f"{path}: job file unreadable ({type(e).__name__})") from None
    validate(job, "job.schema.json", f"job {path}")
    base = os.path.dirname(os.path.abspath(path))
    # relative paths in a job file are relative to the job file
    for c in job["characters"]:
        c["path"] = os.path.join(base, c["path"])
    for o in job["outfits"]:
        for g in o["garments"]:
            g["path"] = os.path.join(base, g["path"])
    job["output_dir"] = os.path.join(base, job["output_dir"])
    return job


def run_job(path: str, quiet: bool = False, progress=None) -> dict:
    """Run every (outfit, character) pair; a failing pair is reported, never fatal.
    progress: as for :func:`sdk.dress` (one callback for all pairs)."""
    from .io import load_character, load_garment
    from .outputs import write_outputs
    from .pipeline import DressOptions, dress

    from .pins import PinSpec

    job = load_job(path)
    job_dir = os.path.dirname(os.path.abspath(path))
    o = job.get("options", {})
    kw = {k: o[k] for k in ("size", "frames", "static_frames", "seed", "quality") if k in o}
    if "cache_dir" in job:
        kw["cache_dir"] = job["cache_dir"]
    opts = DressOptions(quiet=quiet, **kw)
    results = []
    for oi, outfit in enumerate(job["outfits"]):
        # labels become one safe path component: a name cannot write outside output_dir
        oname = safe_label(outfit.get("name", ""), f"outfit{oi}")
        for ci, cdesc in enumerate(job["characters"]):
            cname = safe_label(cdesc.get("name", os.path.splitext(os.path.basename(cdesc["path"]))[0]), f"character{ci}")
            out_dir = os.path.join(job["output_dir"], f"{oname}__{cname}")
            try:
                ch = load_character(cdesc["path"], units=cdesc.get("units", "auto"), up=cdesc.get("up", "auto"))
                gs = []
                for gi, gd in enumerate(outfit["garments"]):
                    g = load_garment(gd["path"], units=gd.get("units", "auto"), up=gd.get("up", "y"),
                                     layer=gd.get("layer", gi), material=gd.get("material", "cotton"))
                    g.materials = dict(gd.get("materials", {}))
                    g.pins = [PinSpec.from_json(pd, job_dir, f"outfits[{oi}].garments[{gi}].pins[{k}]")
                              for k, pd in enumerate(gd.get("pins", []))]
                    gs.append(g)
                res = dress(gs, ch, opts, progress=progress)
                outputs = write_outputs(res, out_dir, formats=tuple(o.get("formats", ("obj", "glb"))),
                                        rigged=o.get("rigged", True), preview=o.get("preview", True))
                results.append(res.manifest(outputs))
            except LuivitonError as e:
                results.append({"ok": False, "sdk_version": __version__, "error": type(e).__name__,
                                "message": str(e), "character": cdesc["path"],
                                "garments": [g["path"] for g in outfit["garments"]]})
    summary = {"ok": all(r["ok"] for r in results), "sdk_version": __version__, "results": results}
    validate(summary, "result.schema.json", "batch summary")
    os.makedirs(job["output_dir"], exist_ok=True)
    from .io import write_text_atomic

    write_text_atomic(os.path.join(job["output_dir"], "batch.result.json"), json.dumps(summary, indent=1))
    return summary
