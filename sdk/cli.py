"""The ``luiviton`` command line.

Every option, path and preset is checked before the first heavy stage (:func:`preflight`):
a bad one ends the run with exit status 2 and one line naming the option. Exit 3 is kept for
SDK bugs only. Progress goes to stderr (a bar on a terminal, plain lines otherwise) or, with
``--progress json``, to stdout as one JSON object per line (``schemas/progress_event.schema.json``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from . import __version__
from .defaults import TRANSITION_FRAMES
from .errors import LuivitonError, OptionsError

DRESS_EXAMPLES = """\
examples:
  luiviton dress shirt.obj hero.glb -o out/                     dress one garment
  luiviton dress tshirt.obj jacket.obj hero.glb -o out/         layered outfit, inner first
  luiviton dress cape.obj hero.glb -o out/ --pin collar --fix @hem.txt
  luiviton dress shirt.obj hero.glb -o out/ --quality draft --frames 12 --progress json

pins: --pin SOURCE rides on the body surface where it starts (like a waistband); --fix SOURCE
stays where it is. SOURCE is an OBJ group / glTF mesh or material name, @FILE (vertex indices,
whitespace- or comma-separated, 0-based) or color:R,G,B (vertices of that vertex colour, 0-1).
"""


_T0 = [time.perf_counter()]   # start of the current main() call: 't' of the CLI's own events


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line as one line (exit 2) instead of usage + error."""

    def error(self, message):
        raise _UsageError(f"{message} (see: {self.prog} --help)")


# ----------------------------------------------------------------------------- commands

def _inspect(args, progress) -> dict:
    import numpy as np

    from .io import load_mesh

    m = load_mesh(args.mesh, units=args.units, up=args.up)
    _, counts = np.unique(np.sort(m.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1),
                          axis=0, return_counts=True)
    lo, hi = m.bounds()
    return {
        "file": m.source, "vertices": m.n_vertices, "faces": m.n_faces,
        "unit_detected": m.frame.unit, "up_axis": m.frame.up,
        "bbox_min_m": lo.round(4).tolist(), "bbox_max_m": hi.round(4).tolist(),
        "height_m": round(float(hi[1] - lo[1]), 4),
        "components": int(m.vertex_pieces().max() + 1),
        "groups": m.group_names, "materials": m.material_names,
        "uvs": None if m.uvs is None else int(len(m.uvs)),
        "boundary_edges": int((counts == 1).sum()), "nonmanifold_edges": int((counts > 2).sum()),
        "skin_joints": None if m.skin is None else len(m.skin.joint_names),
    }


def _size_arg(args):
    if getattr(args, "auto_size", False):
        return "auto"
    if getattr(args, "size_xyz", None):
        return [float(x) for x in args.size_xyz]
    return getattr(args, "size", None)


def _dress_options(args, **over):
    from .pipeline import DressOptions

    kw = dict(size=_size_arg(args), material=args.material, quiet=True,
              frames=args.frames, static_frames=args.static_frames, quality=args.quality,
              correspondence=args.correspondence, facing=args.facing.replace("-", "_"),
              # not a CLI option: short runs collide with the character in all the frames they have
              character_frames=max(0, min(DressOptions.character_frames, args.frames + args.static_frames)))
    if args.cache_dir is not None:
        kw["cache_dir"] = None if args.cache_dir == "" else args.cache_dir
    kw.update(over)
    return DressOptions(**kw)


def _formats(args):
    return tuple(dict.fromkeys(args.format)) if args.format else ("obj", "glb")


def _pin_specs(args) -> list:
    from .pins import parse_pin

    return ([parse_pin(s, "attach", "--pin") for s in args.pin or []]
            + [parse_pin(s, "fix", "--fix") for s in args.fix or []])


def preflight(args) -> dict:
    """Everything a user can get wrong, checked in well under 2 s before any heavy stage:
    options, materials, sizes, frame counts, output folder / preview / cache folder writable,
    no output on an input file, inputs loadable, pins resolvable. Returns what the run needs."""
    from .io import load_character, load_garment
    from .io.paths import check_not_input, check_output_file, check_results_not_inputs, check_writable_dir, output_stem
    from .pins import assign_pins

    opts = _dress_options(args)
    try:
        opts.validate()
    except OptionsError as e:  # name the command-line option, not the API field
        raise OptionsError(str(e).replace("options.static_frames", "--static-frames")
                           .replace("options.frames", "--frames").replace("options.material", "--material")
                           .replace("options.size", "--size")) from None
    if opts.correspondence == "auto":
        from .models import check_models

        check_models()   # corrupted / mismatching model files: ModelFileError naming the file
    resize_size = _size_arg(args)
    specs = _pin_specs(args)
    inputs = list(args.garments) + [args.character] + [s.file for s in specs if s.file]
    check_writable_dir(args.output, "--output")
    if opts.cache_dir:
        check_writable_dir(opts.cache_dir, "--cache-dir" if args.cache_dir else "LUIVITON_CACHE")
    preview = args.preview or True
    if args.preview:
        check_output_file(args.preview, "--preview", (".png",))
        check_not_input(args.preview, inputs, "--preview")
    names = [os.path.splitext(os.path.basename(g))[0] for g in args.garments]
    char_name = os.path.splitext(os.path.basename(args.character))[0]
    check_results_not_inputs(args.output, output_stem(names, char_name), inputs, "--output")
    garments = [load_garment(g) for g in args.garments]
    character = load_character(args.character)
    assign_pins(specs, garments)
    return dict(options=opts, garments=garments, character=character, preview=preview,
                formats=_formats(args), size=resize_size)


def _dress(args, progress) -> dict:
    run = preflight(args)   # before the heavy imports: a bad option fails in a fraction of a second
    from .outputs import write_outputs
    from .pipeline import dress, resize

    opts = run["options"]
    if args.cmd == "resize":
        from dataclasses import replace

        base = dress(run["garments"], run["character"], replace(opts, size=None), progress=progress)
        res = resize(base, run["size"], progress=progress)
    else:
        res = dress(run["garments"], run["character"], opts, progress=progress)
    progress.stage("outputs", "running")
    t0 = progress.clock()
    outputs = write_outputs(res, args.output, formats=run["formats"], rigged=not args.no_rig, preview=run["preview"],
                            garment_only=args.garment_only, rest_obj=args.rest_obj)
    progress.stage("outputs", "done", progress.clock() - t0)
    return res.manifest(outputs)


def _demo(args, progress) -> dict:
    from .demo import DEMO_CHARACTER, DEMO_GARMENT

    args.garments, args.character, args.cmd = [DEMO_GARMENT], DEMO_CHARACTER, "dress"
    return _dress(args, progress)


def _batch(args, progress) -> dict:
    from .batch import load_job, run_job
    from .io.paths import check_writable_dir

    job = load_job(args.job)            # schema errors name the field, before any pair runs
    check_writable_dir(job["output_dir"], f"{args.job}: output_dir")

    def events(ev: dict) -> None:       # the batch's events, on the command's clock and reporter
        progress.emit(ev["event"], **{k: v for k, v in ev.items() if k not in ("v", "event", "t")})

    return run_job(args.job, engine=args.engine, address=args.address, workers=args.workers,
                   resume=args.resume, progress=events)


def _cache(args, progress) -> dict:
    from .cache import cache_usage, clear_cache, default_cache_dir

    d = args.cache_dir or default_cache_dir()
    if args.clear:
        return {"cache_dir": d, "removed_files": clear_cache(d)}
    return cache_usage(d)


def _models(args, progress) -> dict:
    from .models import list_models, verify_models

    if args.action == "verify":
        return verify_models(against_shipped=args.against_shipped)
    return list_models()


# ----------------------------------------------------------------------------- parser

def _add_output_options(q, output_required: bool = True) -> None:
    if output_required:
        q.add_argument("-o", "--output", required=True, metavar="DIR",
                       help="output folder (created; must be writable; inputs are never overwritten)")
    else:
        q.add_argument("-o", "--output", default="out/demo", metavar="DIR", help="output folder (default: out/demo)")
    g = q.add_mutually_exclusive_group()
    g.add_argument("--size", type=float, metavar="F",
                   help="uniform garment size factor in (0.3, 3] (1.05 = 5%% larger rest shape)")
    g.add_argument("--size-xyz", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="garment size factors along x (width), y (height), z (depth), each in (0.3, 3]")
    g.add_argument("--auto-size", action="store_true", help="size from the character fit's xyz scale s")
    q.add_argument("--material", metavar="NAME",
                   help="fabric preset for every garment: cotton, denim, silk, jersey, leather, wool, polyester "
                        "(schemas/materials.json)")
    q.add_argument("--preview", metavar="PNG", help="preview image path, .png (default: in the output folder)")
    q.add_argument("--format", action="append", choices=["obj", "glb", "gltf", "garment.glb", "garment.gltf"],
                   help="output format, repeatable (default: both obj and glb); glb/gltf: the character's file "
                        "with the garment added, bound to its skin; garment.glb/.gltf: the garment alone on a "
                        "copy of the character's skeleton")
    q.add_argument("--garment-only", action="store_true",
                   help="write glb/gltf as the garment alone, skinned to the character's skeleton")
    q.add_argument("--rest-obj", action="store_true", help="also write the garment in the bind pose (OBJ)")
    q.add_argument("--no-rig", action="store_true", help="do not skin the garment in the GLB")
    q.add_argument("--frames", type=int, default=TRANSITION_FRAMES, metavar="N",
                   help=f"transition frames from the proxy body to the character, 2-500 (default: {TRANSITION_FRAMES})")
    q.add_argument("--static-frames", type=int, default=10, metavar="N",
                   help="settling frames on the character after the transition, 0-500 (default: 10)")
    q.add_argument("--quality", default="standard", choices=["draft", "standard", "high"],
                   help="cloth solver effort: draft is about half the work of standard (default: standard)")
    q.add_argument("--cache-dir", metavar="DIR",
                   help="stage cache folder ('' disables the cache; default: $LUIVITON_CACHE or ~/.cache/luiviton)")
    q.add_argument("--correspondence", default="auto", choices=["auto", "nearest"],
                   help="'nearest': nearest-point projection onto the proxy instead of the networks "
                        "(the baseline, named as such in the result)")
    q.add_argument("--facing", default="auto", choices=["auto", "check", "as-given"],
                   help="'auto' (default): a character measured as turned away from +z (by 90, 180 or 270 "
                        "degrees) is dressed turned to +z and the drape turned back; 'check': such a character "
                        "is refused; 'as-given': you vouch that it faces +z (skips the measurement)")
    q.add_argument("--pin", action="append", metavar="SOURCE",
                   help="vertices that ride on the body where they start (repeatable; SOURCE: group or "
                        "material name, @FILE of vertex indices, color:R,G,B)")
    q.add_argument("--fix", action="append", metavar="SOURCE",
                   help="vertices that stay where they are in the garment file (repeatable; SOURCE as for --pin)")
    _add_report_options(q)


def _add_report_options(q) -> None:
    q.add_argument("--progress", default="auto", choices=["auto", "bar", "plain", "json", "none"],
                   help="progress on stderr: a bar on a terminal, plain lines otherwise (auto); 'json': one "
                        "JSON object per event on stdout (schemas/progress_event.schema.json), the last one "
                        "carrying the result")
    q.add_argument("--quiet", action="store_true", help="no progress output (same as --progress none)")
    q.add_argument("--json", action="store_true", help="print the result as JSON instead of the summary")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="luiviton", description="Dress any rest-posed garment onto any posed humanoid character.",
                epilog="run 'luiviton COMMAND --help' for a command's options; 'luiviton demo' dresses the "
                       "bundled garment on the bundled character.")
    p.add_argument("--version", action="version", version=f"luiviton {__version__}")
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=_Parser)
    q = sub.add_parser("inspect", help="print what the SDK sees in a mesh file (units, axes, topology)")
    q.add_argument("mesh", help="mesh file (.obj, .glb, .gltf, .ply, ...)")
    q.add_argument("--units", default="auto", choices=["auto", "m", "cm", "mm"],
                   help="the file's length unit (default: detected from its size)")
    q.add_argument("--up", default="y", choices=["auto", "y", "z"], help="the file's up axis (default: y)")
    q.add_argument("--json", action="store_true", help="print the report as JSON")
    q.set_defaults(func=_inspect)
    for name, hlp in (("dress", "dress garment(s) onto a character"),
                      ("resize", "dress, then re-fit with a new size (only the cloth stage re-runs)")):
        q = sub.add_parser(name, help=hlp, description=hlp, epilog=DRESS_EXAMPLES,
                           usage=f"luiviton {name} GARMENT... CHARACTER -o DIR [options]",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        q.add_argument("meshes", nargs="+", metavar="GARMENT... CHARACTER",
                       help="one or more garment files (inner first), then the character file")
        _add_output_options(q)
        q.set_defaults(func=_dress)
    q = sub.add_parser("demo", help="dress the bundled demo garment on the bundled character")
    _add_output_options(q, output_required=False)
    q.set_defaults(func=_demo)
    q = sub.add_parser("batch", help="run a job file: garments x characters (schemas/job.schema.json)")
    q.add_argument("job", help="job file (JSON)")
    q.add_argument("--engine", default="local", choices=["local", "ray"],
                   help="local: this process (or --workers processes); ray: Ray tasks (pip install 'luiviton[ray]')")
    q.add_argument("--address", help="Ray cluster to join (auto, or ray://head:10001); default: a local instance")
    q.add_argument("--workers", type=int, help="processes (local engine) or CPUs of the local Ray instance")
    q.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="skip pairs whose outputs are complete and valid (default); --no-resume redoes every pair")
    _add_report_options(q)
    q.set_defaults(func=_batch)
    q = sub.add_parser("models", help="list the ONNX models in use, or verify them ('models verify')")
    q.add_argument("action", nargs="?", default="list", choices=["list", "verify"],
                   help="list (default): name, version, sha256, size, opset, inputs/outputs, training record; "
                        "verify: checksums and golden outputs")
    q.add_argument("--against-shipped", action="store_true",
                   help="verify: compare the models in $LUIVITON_MODELS output by output with the shipped ones")
    q.add_argument("--json", action="store_true", help="print the report as JSON")
    q.set_defaults(func=_models)
    q = sub.add_parser("cache", help="show the stage cache's size (entries, bytes per stage) or --clear it")
    q.add_argument("--cache-dir", help="cache folder (default: $LUIVITON_CACHE or ~/.cache/luiviton)")
    q.add_argument("--clear", action="store_true", help="delete every cache entry")
    q.add_argument("--json", action="store_true", help="print the report as JSON")
    q.set_defaults(func=_cache)
    return p


# ----------------------------------------------------------------------------- output

def _fmt_metric(key: str, v) -> tuple[str, str]:
    if v is None:
        return key, "n/a"
    if key == "interpenetration_ratio":
        return "interpenetration (garment vertices inside)", f"{100 * v:.2f} %"
    if key.endswith(".mean_abs_strain"):
        return f"{key[:-16]}: mean |strain|", f"{100 * v:.2f} %"
    if key.endswith(".p95_abs_strain"):
        return f"{key[:-15]}: p95 |strain|", f"{100 * v:.2f} %"
    if key.endswith(".slid") or key == "slid":      # body heights, + = lower than worn
        return (f"{key[:-5]}: slid" if key != "slid" else "slid (worst garment)"), f"{v:+.3f} body heights"
    if key == "character_fit_chamfer":
        return "character fit Chamfer / height^2", f"{v:.2e}"
    if key == "clipping_faces":
        return "clipping faces (cloth through the character)", f"{100 * v:.2f} %"
    if key == "fit_clipping_faces":
        return "fit clipping faces (fitted proxy through the garment)", f"{100 * v:.2f} %"
    if key == "proxy_outside_garment":   # a count of covered proxy vertices (garment fit), not a share
        return "proxy vertices outside the garment (fit)", str(int(v))
    if key.endswith("_mm"):
        return key[:-3].replace("_", " "), f"{v:.1f} mm"
    return key.replace("_", " "), f"{v:.4g}" if isinstance(v, float) else str(v)


def _table(title: str, rows: list) -> list:
    if not rows:
        return []
    w = max(len(k) for k, _ in rows)
    return [title] + [f"  {k:<{w}}  {v}" for k, v in rows]


def format_summary(m: dict) -> str:
    """A dressing manifest as aligned text with units."""
    lines = [f"dressed {' + '.join(os.path.basename(g) for g in m['garments'])} "
             f"on {os.path.basename(m['character'])}"]
    lines += _table("outputs:", [(k, v) for k, v in m.get("outputs", {}).items()])
    t = m.get("timings_s", {})
    lines += _table("stages:", [(k, f"{v:7.2f} s" + (f"  ({m['cache'][k]})" if k in m.get("cache", {}) else ""))
                                for k, v in t.items()])
    lines += _table("metrics:", [_fmt_metric(k, v) for k, v in m.get("metrics", {}).items()])
    for k in ("fallbacks", "warnings"):
        if m.get(k):
            lines += [f"{k}:"] + [f"  - {x}" for x in m[k]]
    return "\n".join(lines)


def _format_batch(s: dict) -> str:
    c = s["counts"]
    lines = [f"batch ({s['engine']}): {c['done']} dressed, {c['skipped']} already done, {c['failed']} failed "
             f"of {c['pairs']} pairs in {s['wall_s']:.1f} s; summary {os.path.join(s['output_dir'], 'job.result.json')}"]
    for p in s["pairs"]:
        if p["status"] == "failed":
            lines.append(f"  failed  {p['name']}: {p['error']}: {p['message']}")
        else:
            ip = p.get("metrics", {}).get("interpenetration_ratio")
            extra = f"  (interpenetration {100 * ip:.2f} %)" if isinstance(ip, (int, float)) else ""
            lines.append(f"  {p['status']:<7s} {p['name']}{extra}")
    return "\n".join(lines)


def _format_inspect(info: dict) -> str:
    w = max(len(k) for k in info)
    unit = {"height_m": " m", "bbox_min_m": " m", "bbox_max_m": " m"}
    return "\n".join(f"{k:<{w}}  {v}{unit.get(k, '')}" for k, v in info.items())


def _print_result(args, out: dict) -> None:
    if args.progress == "json":
        t = round(time.perf_counter() - _T0[0], 3)
        print(json.dumps({"v": 1, "event": "done", "t": t, "ok": bool(out.get("ok", True)), "result": out}), flush=True)
    elif getattr(args, "json", False):
        print(json.dumps(out, indent=1))
    elif args.cmd == "inspect":
        print(_format_inspect(out))
    elif args.cmd == "batch":
        print(_format_batch(out))
    elif args.cmd == "models":
        from .models import format_report

        print(format_report(out))
    else:
        print(format_summary(out))


def _fail(args, kind: str, message: str, code: int) -> int:
    message = " ".join(str(message).split())  # one line, whatever the exception text held
    if getattr(args, "progress", None) == "json":
        t = round(time.perf_counter() - _T0[0], 3)
        print(json.dumps({"v": 1, "event": "error", "t": t, "ok": False, "error": kind, "message": message}), flush=True)
    elif getattr(args, "json", False):
        print(json.dumps({"ok": False, "sdk_version": __version__, "error": kind, "message": message}))
    else:
        print(f"luiviton: error: {message}", file=sys.stderr)
    return code


def _argv_wants(argv, flag: str, value: str | None = None) -> bool:
    for i, a in enumerate(argv):
        if value is None and a == flag:
            return True
        if value is not None and (a == f"{flag}={value}" or (a == flag and argv[i + 1:i + 2] == [value])):
            return True
    return False


def main(argv=None) -> int:
    from .progress import Progress, reporter

    _T0[0] = time.perf_counter()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv:
        parser.print_help()
        return 2
    try:
        args = parser.parse_args(argv)
    except _UsageError as e:
        ns = argparse.Namespace(json=_argv_wants(argv, "--json"),
                                progress="json" if _argv_wants(argv, "--progress", "json") else "auto")
        return _fail(ns, "UsageError", str(e), 2)
    if args.cmd is None:
        parser.print_help()
        return 2
    if args.cmd in ("inspect", "models", "cache"):
        args.progress = "none"
    if hasattr(args, "meshes"):
        if len(args.meshes) < 2:
            return _fail(args, "UsageError", "give at least one garment and a character "
                         f"(see: luiviton {args.cmd} --help)", 2)
        args.garments, args.character = args.meshes[:-1], args.meshes[-1]
    mode = "none" if getattr(args, "quiet", False) else args.progress
    progress = Progress(reporter(mode), clock=time.perf_counter)
    progress.t0 = _T0[0]
    if mode == "json":
        progress.emit("start", command=args.cmd, sdk_version=__version__)
    try:
        out = args.func(args, progress)
    except LuivitonError as e:
        return _fail(args, type(e).__name__, str(e), 2)
    except KeyboardInterrupt:
        return _fail(args, "Interrupted", "interrupted", 130)
    except Exception as e:  # an SDK bug: still one clear line unless debugging
        if os.environ.get("LUIVITON_DEBUG"):
            raise
        return _fail(args, "InternalError", f"{type(e).__name__}: {e} (set LUIVITON_DEBUG=1 for a traceback "
                     "and please report it)", 3)
    _print_result(args, out)
    if args.cmd in ("models", "batch") and not out.get("ok", True):
        return 1   # batch: some pair failed (each one is in the summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
