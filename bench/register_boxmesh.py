"""Benchmark of the inside-garment fit on box meshes (GarmentCode's pre-simulation layout: flat
front/back panels ~0.45 m apart joined by seam slivers), default options vs the box-mesh preset
(GarmentFitOptions.box_mesh, chosen by sdk.stages.fit_garment when
sdk.solve.cloth.rest.repair_box_mesh_rest detects a box mesh).

Cases:
  * the four GarmentCode samples in shared/data/external/garments, with nearest-point
    correspondences (sdk.stages.garment_correspondence(..., "nearest")) and, when
    sdk/models/garment_corr.onnx exists, with the network's;
  * synthetic box meshes with a known body (tools.synth.cases.make_box_garment),
    with exact and with corrupted (simulated prediction error) correspondences.
Per fit: max/rms |beta|, proxy vertices outside the garment (the default fit's test against
all faces, and the box-aware test of the preset: seam slivers count only for points that
project inside them, not through their plane extended past the strip), share of garment vertices
inside the proxy, stature, feet height, crotch height, seconds; for the synthetic cases the
covered joints' height and position errors against the generating body. The baseline in the
same run is the default options (what fit_garment used before the preset).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/register_boxmesh.py [--quick]
Writes bench/results/register_boxmesh.json and register_boxmesh_{garmentcode,synthetic}.png
(rows: each case default, then preset; columns front/side/back).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
from guard import write_result  # noqa: E402  (bench/guard.py)

import sdk.body as sb  # noqa: E402
from sdk import stages  # noqa: E402
from sdk.io import load_garment  # noqa: E402
from sdk.metrics import interpenetration_ratio  # noqa: E402
from sdk.preview import BODY_RGB, GARMENT_RGB, preview_sheet, save_png  # noqa: E402
from sdk.solve.cloth.rest import SLIVER_FACTOR, repair_box_mesh_rest  # noqa: E402
from sdk.solve.register import GarmentFitOptions, fit_inside_garment, proxy_outside_garment  # noqa: E402
from sdk.solve.register.fit import _orient_normals, sliver_faces  # noqa: E402
from sdk.solve.register.geom import boundary_vertices  # noqa: E402
from tools.synth.cases import corrupt_correspondences, make_box_garment  # noqa: E402
from sdk.solve.register.terms import bary_matrix  # noqa: E402

GARMENTS = ROOT.parent / "shared" / "data" / "external" / "garments"
# the measurement bodies the samples were cut for (shared/data/external/MANIFEST.md): stature and
# crotch level (m); context for the fitted proxy's, not a target the nearest baseline can reach
MEASUREMENT_BODY = {"sample_shirt_longsleeve": ("tall_male_188", 1.88, 0.835),
                    "sample_shorts": ("tall_male_188", 1.88, 0.835),
                    "sample_skirt_pencil_slit": ("petite_female_158", 1.58, 0.702),
                    "sample_dress_wrap": ("petite_female_158", 1.58, 0.702)}


def crotch_vertex(body) -> int:
    """Lowest rest-proxy vertex on the midline between the legs (a landmark for the crotch)."""
    v, J = body.v_template, body.J_template
    mid = np.nonzero((np.abs(v[:, 0]) < 0.01) & (v[:, 1] > J[4, 1]) & (v[:, 1] < J[0, 1]))[0]
    return int(mid[np.argmin(v[mid, 1])])


def outside_counts(body, verts, gv, gf, face_id, bary):
    """Covered proxy vertices outside the garment (the fit's coverage rule and test): plain test
    against all faces, and box-aware (seam slivers only where the point projects inside them)."""
    S = bary_matrix(body.faces, face_id, bary, body.V)
    dcov, _ = cKDTree(S @ body.canonical).query(body.canonical)
    covered = np.where(dcov <= GarmentFitOptions.cover_radius)[0]
    outward, _ = _orient_normals(gv, gf, S @ verts)
    bnd = boundary_vertices(gf, len(gv))
    bt = cKDTree(gv[bnd]) if bnd.any() else None
    out = []
    for max_edge in (None, SLIVER_FACTOR):
        sd, valid, _ = proxy_outside_garment(verts, body.faces, covered, gv, gf, outward,
                                             boundary_tree=bt, sliver=sliver_faces(gv, gf, max_edge))
        out.append(int(np.sum(valid & (sd > 0))))
    return out


def run_fit(body, gv, gf, fid, bary, conf, opts, icrotch):
    t = time.perf_counter()
    fit = fit_inside_garment(body, gv, gf, fid, bary, conf, options=opts)
    dt = time.perf_counter() - t
    o = body.forward(fit.theta_c, fit.beta_c, fit.transl)
    v = o.vertices
    oa, op = outside_counts(body, v, gv, gf, fid, bary)
    row = dict(seconds=dt, stop=fit.stop_reason, evals=fit.stats["n_evals"],
               beta_max=float(np.abs(fit.beta_c).max()),
               beta_rms=float(np.sqrt(np.mean(fit.beta_c ** 2))), betas=fit.beta_c.tolist(),
               outside_all_faces=oa, outside_box_aware=op,
               interpenetration=interpenetration_ratio(gv, v, body.faces),
               stature=float(np.ptp(v[:, 1])), feet_y=float(v[:, 1].min()),
               crotch_y=float(v[icrotch, 1]),
               arm_pose=(fit.stats["arm_pose"] or {}).get("below_horizontal_deg"))
    return row, o


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer synthetic cases")
    args = ap.parse_args()
    body = sb.load_default_body()
    icrotch = crotch_vertex(body)
    presets = {"default_baseline": GarmentFitOptions(), "box_mesh_preset": GarmentFitOptions.box_mesh()}
    t_all = time.time()
    res = dict(machine=dict(python=platform.python_version(), numpy=np.__version__,
                            cpu_count=os.cpu_count(), threads=os.environ.get("OPENBLAS_NUM_THREADS")),
               garmentcode=[], synthetic=[])

    # ---- GarmentCode samples ----------------------------------------------------------------
    sources = ["nearest"] + (["network"] if os.path.exists(stages.model_path("garment_corr")) else [])
    if "network" not in sources:
        print("network correspondences: sdk/models/garment_corr.onnx missing, nearest-point only")
    panels = []
    for path in sorted(glob.glob(str(GARMENTS / "*.obj"))):
        name = Path(path).stem
        g = load_garment(path)
        gv, gf = g.vertices, g.faces
        rep = repair_box_mesh_rest(gv, gf)
        for src in sources:
            corr = stages.garment_correspondence(gv, gf, body, "nearest" if src == "nearest" else "auto")
            for pname, opts in presets.items():
                row, o = run_fit(body, gv, gf, corr.face_id, corr.bary, corr.confidence, opts, icrotch)
                mb = MEASUREMENT_BODY.get(name, ("?", np.nan, np.nan))
                row.update(case=name, correspondences=corr.method, options=pname,
                           box_mesh_detected=rep.rest_triangles is not None,
                           measurement_body=mb[0], measurement_stature=mb[1], measurement_crotch_y=mb[2])
                res["garmentcode"].append(row)
                print(f"{name[7:]:20s} {src:8s} {pname:16s} |b| max {row['beta_max']:.2f} rms {row['beta_rms']:.2f}  "
                      f"outside all/box-aware {row['outside_all_faces']:4d}/{row['outside_box_aware']:3d}  "
                      f"interpen {row['interpenetration']*100:5.2f}%  stature {row['stature']:.3f} "
                      f"feet {row['feet_y']:+.3f} crotch {row['crotch_y']:.3f} (body {mb[2]:.3f})  "
                      f"{row['seconds']:4.1f}s", flush=True)
                if src == "nearest":
                    panels.append([(o.vertices, body.faces, BODY_RGB), (gv, gf, GARMENT_RGB[0])])

    # ---- synthetic box meshes with a known body ---------------------------------------------
    cases = [("shirt", 1), ("longsleeve", 2), ("shorts", 3), ("trousers", 4), ("dress", 5)]
    if args.quick:
        cases = cases[:2] + cases[3:4]
    spanels = []
    for kind, seed in cases:
        g = make_box_garment(body, seed, kind)
        gt = body.forward(g.params["pose"], g.params["betas"], g.params["transl"])
        used = np.unique(body.vertex_part24[g.source_vertex])
        gt_out = outside_counts(body, gt.vertices, g.vertices, g.faces, g.face_id, g.bary)
        cf, cb, _ = corrupt_correspondences(body, g.face_id, g.bary, seed=seed, swap_frac=0.03,
                                            outlier_frac=0.02, jitter=0.2)
        for src, (fid, bary) in (("ground_truth", (g.face_id, g.bary)), ("corrupted_simulated", (cf, cb))):
            for pname, opts in presets.items():
                row, o = run_fit(body, g.vertices, g.faces, fid, bary, None, opts, icrotch)
                jerr = np.linalg.norm(o.joints[used] - gt.joints[used], axis=1)
                row.update(case=f"{kind}/{seed}", correspondences=src, options=pname,
                           gt_beta_max=float(np.abs(g.params["betas"]).max()),
                           gt_body_outside_all_faces=gt_out[0], gt_body_outside_box_aware=gt_out[1],
                           joint_err_mean_m=float(jerr.mean()), joint_err_max_m=float(jerr.max()),
                           joint_dy_max_m=float(np.abs(o.joints[used, 1] - gt.joints[used, 1]).max()),
                           vertex_err_mean_m=float(np.linalg.norm(o.vertices - gt.vertices, axis=1).mean()))
                res["synthetic"].append(row)
                print(f"synthetic {kind:10s} {src:19s} {pname:16s} |b| max {row['beta_max']:5.2f} (gt {row['gt_beta_max']:.2f})  "
                      f"outside all/box-aware {row['outside_all_faces']:4d}/{row['outside_box_aware']:3d} (gt body {gt_out[0]}/{gt_out[1]})  "
                      f"joint err {row['joint_err_mean_m']*100:5.1f} cm, |dy| max {row['joint_dy_max_m']*100:5.1f} cm  "
                      f"{row['seconds']:4.1f}s", flush=True)
                if src == "ground_truth":
                    spanels.append([(o.vertices, body.faces, BODY_RGB), (g.vertices, g.faces, GARMENT_RGB[1])])

    # ---- summary --------------------------------------------------------------------------
    def summ(rows):
        return dict(n=len(rows), beta_max=max(r["beta_max"] for r in rows),
                    beta_rms_mean=float(np.mean([r["beta_rms"] for r in rows])),
                    outside_box_aware_total=int(sum(r["outside_box_aware"] for r in rows)),
                    outside_all_faces_total=int(sum(r["outside_all_faces"] for r in rows)),
                    seconds_mean=float(np.mean([r["seconds"] for r in rows])),
                    **({"joint_err_mean_m": float(np.mean([r["joint_err_mean_m"] for r in rows])),
                        "joint_dy_max_m": float(max(r["joint_dy_max_m"] for r in rows))}
                       if "joint_err_mean_m" in rows[0] else {}))
    summary = {}
    for part in ("garmentcode", "synthetic"):
        for key in sorted({(r["correspondences"], r["options"]) for r in res[part]}):
            summary[f"{part}/{key[0]}/{key[1]}"] = summ([r for r in res[part]
                                                          if (r["correspondences"], r["options"]) == key])
    res["summary"] = summary
    res["total_seconds"] = time.time() - t_all
    print(f"\n{'set':62s} {'n':>2s} {'|b|max':>6s} {'rms':>5s} {'out(box)':>8s} {'out(all)':>8s} "
          f"{'joint err':>9s} {'|dy|max':>7s} {'s/fit':>5s}")
    for k, s in summary.items():
        je = f"{s['joint_err_mean_m']*100:7.1f}cm" if "joint_err_mean_m" in s else f"{'-':>9s}"
        dy = f"{s['joint_dy_max_m']*100:5.1f}cm" if "joint_dy_max_m" in s else f"{'-':>7s}"
        print(f"{k:62s} {s['n']:2d} {s['beta_max']:6.2f} {s['beta_rms_mean']:5.2f} {s['outside_box_aware_total']:8d} "
              f"{s['outside_all_faces_total']:8d} {je} {dy} {s['seconds_mean']:5.1f}")
    out = ROOT / "bench/results"
    out.mkdir(parents=True, exist_ok=True)
    write_result(out / "register_boxmesh.json", res, "register_boxmesh")
    save_png(preview_sheet(panels, size=256), str(out / "register_boxmesh_garmentcode.png"))
    save_png(preview_sheet(spanels, size=200), str(out / "register_boxmesh_synthetic.png"))
    print(f"total {res['total_seconds']:.0f}s; wrote {out / 'register_boxmesh.json'} and the preview sheets")


if __name__ == "__main__":
    main()
