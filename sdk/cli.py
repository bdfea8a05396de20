"""The ``luiviton`` command line."""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from . import __version__
from .errors import LuivitonError


def _inspect(args) -> dict:
    from .io import load_mesh

    m = load_mesh(args.mesh, units=args.units, up=args.up)
    _, counts = np.unique(np.sort(m.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1),
                          axis=0, return_counts=True)
    lo, hi = m.bounds()
    info = {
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
    return info


def _size_arg(args):
    if getattr(args, "auto_size", False):
        return "auto"
    if getattr(args, "size_xyz", None):
        return [float(x) for x in args.size_xyz]
    return getattr(args, "size", None)


def _dress_options(args, **over):
    from .pipeline import DressOptions

    kw = dict(size=_size_arg(args), material=args.material, quiet=args.quiet or args.json,
              frames=args.frames, static_frames=args.static_frames, quality=args.quality,
              correspondence=args.correspondence)
    if args.cache_dir is not None:
        kw["cache_dir"] = None if args.cache_dir == "" else args.cache_dir
    kw.update(over)
    return DressOptions(**kw)


def _formats(args):
    return tuple(args.format) if args.format else ("obj", "glb")


def _dress(args) -> dict:
    from .outputs import write_outputs
    from .pipeline import dress

    res = dress(args.garments, args.character, _dress_options(args))
    outputs = write_outputs(res, args.output, formats=_formats(args), rigged=not args.no_rig,
                            preview=args.preview if args.preview else True)
    return res.manifest(outputs)


def _resize(args) -> dict:
    from .outputs import write_outputs
    from .pipeline import dress, resize

    base = dress(args.garments, args.character, _dress_options(args, size=None))
    res = resize(base, _size_arg(args))
    outputs = write_outputs(res, args.output, formats=_formats(args), rigged=not args.no_rig,
                            preview=args.preview if args.preview else True)
    return res.manifest(outputs)


def _demo(args) -> dict:
    from .demo import run_demo

    return run_demo(args.output, quiet=args.quiet or args.json)


def _batch(args) -> dict:
    from .batch import run_job

    return run_job(args.job, quiet=args.quiet or args.json)


def _cache(args) -> dict:
    from .cache import cache_usage, clear_cache, default_cache_dir

    d = args.cache_dir or default_cache_dir()
    if args.clear:
        return {"cache_dir": d, "removed_files": clear_cache(d)}
    return cache_usage(d)


class _SplitLast(argparse.Action):
    """GARMENT... CHARACTER: the last positional is the character."""

    def __call__(self, parser, ns, values, option_string=None):
        if len(values) < 2:
            parser.error("give at least one garment and a character")
        ns.garments, ns.character = values[:-1], values[-1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="luiviton", description="Dress any garment onto any posed humanoid.")
    p.add_argument("--version", action="version", version=f"luiviton {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("inspect", help="print what the SDK sees in a mesh file (units, axes, topology)")
    q.add_argument("mesh")
    q.add_argument("--units", default="auto", choices=["auto", "m", "cm", "mm"])
    q.add_argument("--up", default="y", choices=["auto", "y", "z"])
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_inspect)
    for name, fn, hlp in (("dress", _dress, "dress garment(s) onto a character"),
                          ("resize", _resize, "dress, then re-fit with a new size (only the cloth stage re-runs)")):
        q = sub.add_parser(name, help=hlp)
        q.add_argument("meshes", nargs="+", metavar="GARMENT... CHARACTER", action=_SplitLast)
        q.add_argument("-o", "--output", required=True, help="output folder")
        g = q.add_mutually_exclusive_group()
        g.add_argument("--size", type=float, help="uniform garment size factor (1.05 = 5%% larger)")
        g.add_argument("--size-xyz", nargs=3, type=float, metavar=("X", "Y", "Z"))
        g.add_argument("--auto-size", action="store_true", help="size from the fitted xyz scale s")
        q.add_argument("--material", help="material preset for every garment (schemas/materials.json)")
        q.add_argument("--preview", metavar="PNG", help="preview image path (default: in the output folder)")
        q.add_argument("--format", action="append", choices=["obj", "glb"])
        q.add_argument("--no-rig", action="store_true", help="do not skin the garment in the GLB")
        q.add_argument("--frames", type=int, default=30)
        q.add_argument("--static-frames", type=int, default=10)
        q.add_argument("--quality", default="standard", choices=["draft", "standard", "high"])
        q.add_argument("--cache-dir", help="stage cache folder ('' disables the cache)")
        q.add_argument("--correspondence", default="auto", choices=["auto", "nearest"],
                       help="'nearest': nearest-point projection onto the proxy instead of the networks "
                            "(the baseline, named as such in the result)")
        q.add_argument("--quiet", action="store_true")
        q.add_argument("--json", action="store_true", help="print the result manifest as JSON")
        q.set_defaults(func=fn)
    q = sub.add_parser("demo", help="dress the bundled demo garment on the bundled character")
    q.add_argument("-o", "--output", default="out/demo")
    q.add_argument("--quiet", action="store_true")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_demo)
    q = sub.add_parser("batch", help="run a job file (schemas/job.schema.json)")
    q.add_argument("job")
    q.add_argument("--quiet", action="store_true")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_batch)
    q = sub.add_parser("cache", help="show the stage cache's size (entries, bytes per stage) or --clear it")
    q.add_argument("--cache-dir", help="cache folder (default: $LUIVITON_CACHE or ~/.cache/luiviton)")
    q.add_argument("--clear", action="store_true", help="delete every cache entry")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_cache)
    return p


def _fail(args, kind: str, message: str, code: int) -> int:
    if getattr(args, "json", False):
        print(json.dumps({"ok": False, "sdk_version": __version__, "error": kind, "message": message}))
    else:
        print(f"luiviton: error: {message}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        out = args.func(args)
    except LuivitonError as e:
        return _fail(args, type(e).__name__, str(e), 2)
    except Exception as e:  # an SDK bug: still one clear line unless debugging
        if os.environ.get("LUIVITON_DEBUG"):
            raise
        return _fail(args, "InternalError", f"{type(e).__name__}: {e} (set LUIVITON_DEBUG=1 for a traceback "
                     "and please report it)", 3)
    if getattr(args, "json", False):
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            print(f"{k:>18}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
