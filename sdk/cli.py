"""The ``luiviton`` command line."""
from __future__ import annotations

import argparse
import json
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
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        out = args.func(args)
    except LuivitonError as e:
        msg = {"ok": False, "error": type(e).__name__, "message": str(e)}
        if getattr(args, "json", False):
            print(json.dumps(msg))
        else:
            print(f"luiviton: error: {e}", file=sys.stderr)
        return 2
    if getattr(args, "json", False):
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            print(f"{k:>18}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
