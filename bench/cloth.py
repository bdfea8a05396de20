"""Benchmark: the XPBD cloth fitting solver (sdk.solve.cloth).

Sections (all in one run, one core):
  garment   a 10k-vertex long-sleeve garment (synthetic, cut from the posed proxy, offset
            ~1.7 cm, subdivided once) moved along a 40-frame transition to a differently
            shaped / posed / scaled proxy body (ground-truth registration).  Goal <= 20 s.
            Beside it, in the same run, the simplest methods a user would try instead:
              * baseline_pbd: plain PBD, 1 step per frame, 10 Jacobi stretch iterations, push-
                out to the nearest body *vertex* (no substeps, no triangles, no friction);
              * baseline_transfer: no simulation: carry each garment vertex with its nearest
                proxy point (offset along the normal) to the target body, then push vertices
                found inside out to the nearest surface point.
  solvers   Jacobi vs graph-coloured Gauss-Seidel on the same garment (strain per CPU second),
            and contact testing all 6 candidate faces every substep (k_near=6) instead of the
            certified 2 (same answer, more work).
  scaling   a sheet draped on a sphere at 5k, 10k, 20k, 40k vertices (10 frames each).
  kernels   constraint projections per second (stretch GS / Jacobi, dihedral bending) and
            exact point-triangle tests per second at 10k vertices.
  robot     the real-character collider: a sheet dropped onto a Fourier robot mesh
            (non-manifold, 176 components, 1.5k duplicate faces).
  garmentcode  a GarmentCode box mesh (flat pre-simulation panels) on the proxy body.
  c_reference  the stretch kernel beside a C reference of the same XPBD Jacobi sweep
            (bench/ref/jacobi_stretch.c, compiled with the system ``cc``; skipped, and said
            so, when there is none).
  scenes    the cloth stage of real pipeline runs (inputs captured by bench/cloth_capture.py:
            the demo drape and resize, third-party box meshes on robots), each run by the
            previous version of the solver (``--old-rev``, extracted with ``git archive`` and
            run in a subprocess) and by this one, interleaved, plus plain PBD; quality of both
            measured by the same code.  Exits non-zero when the new solver is more than 10 %
            worse than the old one on mean / p95 strain, interpenetration or clipping faces
            (resize scenes: their mean over the captured size and RESIZE_PERTURB sizes).

Times: wall (perf_counter) and CPU (process_time) seconds; on a shared machine CPU is the
number to compare.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/cloth.py [--quick]
        [--sections garment,solvers,...] [--old-rev REV] [--scenes DIR]
Writes bench/results/cloth.json (bench/results/cloth_<sections>.json for a subset).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from guard import write_result  # noqa: E402  (bench/guard.py)
from oldtree import BASE_REV, old_tree  # noqa: E402  (bench/oldtree.py)

import trimesh  # noqa: E402

import sdk.body as sb  # noqa: E402
from sdk import metrics  # noqa: E402
from sdk.mesh import vertex_normals  # noqa: E402
from sdk.solve.cloth import ClothOptions, simulate  # noqa: E402
from sdk.solve.cloth.collider import SurfaceFrame, SurfaceTopology, project  # noqa: E402
from sdk.solve.cloth.constraints import BendSet, StretchSet  # noqa: E402
from tools.synth.scenes import grid_sheet, icosphere  # noqa: E402
from sdk.solve.cloth.topology import bending_stencils, unique_edges  # noqa: E402
from tools.synth.cases import make_character, make_garment  # noqa: E402
from sdk.solve.transition import BodySequence, make_transition  # noqa: E402

EXTERNAL = ROOT.parent / "shared" / "data" / "external"
if not EXTERNAL.exists():
    EXTERNAL = Path("/work/shared/data/external")


class Clock:
    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *a):
        self.wall = time.perf_counter() - self.w
        self.cpu = time.process_time() - self.c


def quality(x, rest, faces, body_v, body_f):
    e, _ = unique_edges(faces)
    s = metrics.strain_stats(x, rest, e)
    return dict(interpenetration=metrics.interpenetration_ratio(x, body_v, body_f),
                mean_abs_strain=s["mean_abs"], p95_abs_strain=s["p95_abs"],
                max_stretch=s["max_stretch"])


# ----------------------------------------------------------------------------- baselines
def baseline_pbd(x0, faces, rest, seq: BodySequence, iters=10, thickness=0.004, fps=30.0):
    """Plain PBD: one step per frame, Jacobi stretch, push-out to the nearest body vertex."""
    from scipy.spatial import cKDTree
    N = len(x0)
    e, _ = unique_edges(faces)
    L = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1)
    st = StretchSet(e, L, np.zeros(len(e)), np.zeros(len(e)), N, "jacobi", 1.0)
    st.prepare(np.ones(N))
    x, v, dt = x0.copy(), np.zeros_like(x0), 1.0 / fps
    for k in range(seq.n_frames):
        B = seq.vertices[k]
        n = vertex_normals(B, seq.faces)
        tree = cKDTree(B)
        xp = x + (v + np.array([0, -9.81, 0]) * dt) * dt
        for _ in range(iters):
            st.begin_substep()
            st.project(xp, dt * dt)
        _, i = tree.query(xp)
        d = np.einsum("ij,ij->i", xp - B[i], n[i])
        pen = d < thickness
        xp[pen] += n[i[pen]] * (thickness - d[pen])[:, None]
        v = (xp - x) / dt
        x = xp
    return x


def baseline_transfer(x0, seq: BodySequence, sample_spacing=0.02):
    """No simulation: carry every vertex with its nearest proxy point (normal offset kept) to
    the last body, then push out vertices that ended inside."""
    topo = SurfaceTopology(seq.faces, seq.vertices[0], sample_spacing)
    f0 = SurfaceFrame(topo, seq.vertices[0])
    cand, _ = f0.candidates(x0, 6, 12)
    pr = project(x0, cand, topo, f0.vertices, f0.normals)
    n0 = np.einsum("mk,mkj->mj", pr.bary, f0.normals[topo.faces[pr.face]])
    off = np.einsum("ij,ij->i", x0 - pr.closest, n0)
    f1 = SurfaceFrame(topo, seq.vertices[-1])
    fv = topo.faces[pr.face]
    p1 = np.einsum("mk,mkj->mj", pr.bary, f1.vertices[fv])
    n1 = np.einsum("mk,mkj->mj", pr.bary, f1.normals[fv])
    n1 /= np.linalg.norm(n1, axis=1)[:, None]
    x = p1 + off[:, None] * n1
    cand, _ = f1.candidates(x, 6, 12)
    q = project(x, cand, topo, f1.vertices, f1.normals)
    ins = q.dist < 0.004
    x[ins] = q.closest[ins] + q.normal[ins] * 0.004
    return x


# ----------------------------------------------------------------------------- sections
def garment_case(quick):
    body = sb.load_default_body()
    g = make_garment(body, seed=0, kind="longsleeve")
    v, f = trimesh.remesh.subdivide(g.vertices, g.faces)
    ch = make_character(body, seed=1, pose_amount=0.2, beta_std=0.4, scale_range=(0.95, 1.05),
                        stylise="big_head")
    seq = make_transition(body, g.params, ch.params, 30, 10)
    return body, g, v, f, ch, seq


def bench_garment(quick):
    body, g, v, f, ch, seq = garment_case(quick)
    target, bf = seq.vertices[-1], body.faces
    out = dict(n_vertices=int(len(v)), n_faces=int(len(f)), n_frames=seq.n_frames,
               body_vertices=int(body.V), body_faces=int(len(bf)))
    rest_s = v * seq.scale
    rows = {}
    with Clock() as c:
        r = simulate(v, f, v, seq, ClothOptions(resize="auto"))
    rows["ours_gauss_seidel"] = dict(wall_s=c.wall, cpu_s=c.cpu, **quality(r.vertices, rest_s, f, target, bf),
                                     timings={k: round(x, 3) for k, x in r.timings.items()},
                                     substeps=int(r.stats["substeps"].sum()),
                                     contact_tests=r.info["contact_tests"],
                                     full_contact_tests=r.info["full_contact_tests"],
                                     projections_per_s=r.info["projections_per_s"],
                                     options=dict(substeps=20, stretch_iterations=4, bend_every=2))
    with Clock() as c:
        xb = baseline_pbd(v, f, rest_s, seq)
    rows["baseline_pbd_1step_10iter_vertex_pushout"] = dict(wall_s=c.wall, cpu_s=c.cpu,
                                                            **quality(xb, rest_s, f, target, bf))
    with Clock() as c:
        xt = baseline_transfer(v, seq)
    rows["baseline_transfer_nearest_point"] = dict(wall_s=c.wall, cpu_s=c.cpu,
                                                   **quality(xt, rest_s, f, target, bf))
    out["rows"] = rows
    out["initial_interpenetration"] = metrics.interpenetration_ratio(v, seq.vertices[0], bf)
    return out, (body, g, v, f, seq)


def bench_solvers(ctx, quick):
    body, g, v, f, seq = ctx
    rest_s = v * seq.scale
    rows = {}
    configs = {"jacobi_relax1.5_sub20_it4": dict(method="jacobi"),
               "gauss_seidel_sub20_it2": dict(stretch_iterations=2),
               "gauss_seidel_sub40_it1": dict(substeps=40, stretch_iterations=1, bend_every=1),
               "gauss_seidel_all_6_candidates_each_substep": dict(k_near=6)}
    if quick:
        configs = {k: configs[k] for k in ("jacobi_relax1.5_sub20_it4",
                                           "gauss_seidel_all_6_candidates_each_substep")}
    for name, kw in configs.items():
        with Clock() as c:
            r = simulate(v, f, v, seq, ClothOptions(resize="auto", **kw))
        rows[name] = dict(wall_s=c.wall, cpu_s=c.cpu,
                          **quality(r.vertices, rest_s, f, seq.vertices[-1], body.faces))
    return rows


def bench_scaling(quick):
    sv, sf = icosphere(4, 0.3)
    rows = {}
    sizes = (71, 100, 141, 200) if not quick else (71, 100)
    for n in sizes:
        v, f = grid_sheet(n, 1.0, y=0.31)
        body = BodySequence.static(sv, sf, 10)
        with Clock() as c:
            r = simulate(v, f, v, body, ClothOptions())
        rows[str(n * n)] = dict(wall_s=c.wall, cpu_s=c.cpu, cpu_per_frame_s=c.cpu / 10,
                                cpu_per_substep_ms=1e3 * c.cpu / r.stats["substeps"].sum(),
                                timings={k: round(x, 3) for k, x in r.timings.items()},
                                penetrations=int(r.stats["penetrations"][-1]))
    return rows


def bench_kernels():
    v, f = grid_sheet(100, 1.0)
    N = len(v)
    e, _ = unique_edges(f)
    st_idx, _ = bending_stencils(f)
    L = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    x = v + np.random.default_rng(0).normal(scale=1e-3, size=v.shape)
    w = np.ones(N)
    out = {}
    for m in ("jacobi", "gauss_seidel"):
        S = StretchSet(e, L, np.full(len(e), 1e-8), np.full(len(e), 1e-6), N, m)
        S.prepare(w)
        xx = x.copy()
        with Clock() as c:
            for _ in range(50):
                S.project(xx, 1e-5)
        out[f"stretch_{m}"] = dict(constraints=len(e), per_pass_ms=1e3 * c.cpu / 50,
                                   projections_per_s=len(e) * 50 / c.cpu)
    B = BendSet(st_idx, np.zeros(len(st_idx)), np.full(len(st_idx), 1e-3), N)
    B.prepare(w)
    with Clock() as c:
        for _ in range(20):
            B.project(xx, 1e-5)
    out["bend_dihedral_jacobi"] = dict(constraints=len(st_idx), per_pass_ms=1e3 * c.cpu / 20,
                                       projections_per_s=len(st_idx) * 20 / c.cpu)
    sv, sf = icosphere(5, 0.3)
    topo = SurfaceTopology(sf, sv, 0.02)
    fr = SurfaceFrame(topo, sv)
    p = v + [0, 0.31, 0]
    with Clock() as c:
        cand, _ = fr.candidates(p, 6, 12)
    out["kd_candidates_10k"] = dict(ms=1e3 * c.cpu)
    with Clock() as c:
        for _ in range(10):
            project(p, cand, topo, fr.vertices, fr.normals, fr.vertices_T)
    out["point_triangle_tests"] = dict(per_s=len(p) * 6 * 10 / c.cpu)
    with Clock() as c:
        SurfaceFrame(topo, sv)
    out["surface_frame_build_20k_faces"] = dict(ms=1e3 * c.cpu)
    return out


def bench_robot(quick):
    path = EXTERNAL / "bodies" / "fourier_gr2_arm_raised_knees_bent.obj"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    m = trimesh.load(path, process=False)
    cv, cf = np.asarray(m.vertices), np.asarray(m.faces)
    # a 60 x 60 cm sheet dropped from above the shoulders: it lands on head, shoulders and
    # the raised arm.  The proxy is a tiny far-away sphere: the robot is the collider of
    # every frame (character_frames = all).
    top = cv[:, 1].max()
    v, f = grid_sheet(61, 0.6, y=top - 0.25, center=(float(np.median(cv[:, 0])), 0.0))
    far_v, far_f = icosphere(1, 0.05, (0, -5, 0))
    T = 30 if not quick else 12
    seq = BodySequence(np.repeat(far_v[None], T, 0), far_f, character_vertices=cv,
                       character_faces=cf, character_frames=T)
    inside0 = metrics.interpenetration_ratio(v, cv, cf)
    with Clock() as c:
        r = simulate(v, f, v, seq, ClothOptions())
    return dict(robot=path.name, robot_vertices=int(len(cv)), robot_faces=int(len(cf)),
                sheet_vertices=int(len(v)), frames=T, wall_s=c.wall, cpu_s=c.cpu,
                sdf_build_s=r.timings["character_sdf"], initial_inside=inside0,
                final_interpenetration=metrics.interpenetration_ratio(r.vertices, cv, cf),
                solver_penetrations=int(r.stats["penetrations"][-1]),
                duplicates_removed=int(r.info["character_duplicate_faces_removed"]),
                mean_abs_strain=float(r.stats["mean_abs_strain"][-1]),
                lowest_point_y=float(r.vertices[:, 1].min()))


def pattern_rest_triangles(verts, faces, panels_txt):
    """Per-face rest triangles of a GarmentCode box mesh: every face is moved back into the
    plane of its panel (the box mesh merges seam vertices at the midpoint between the two
    panels, so faces beside a seam span the 20-45 cm gap in 3D but not in the pattern)."""
    lines = Path(panels_txt).read_text().split()
    names = sorted({p for ln in lines for p in ln.split(",")})
    idx = {n: i for i, n in enumerate(names)}
    member = np.zeros((len(verts), len(names)), bool)
    for i, ln in enumerate(lines):
        member[i, [idx[p] for p in ln.split(",")]] = True
    common = member[faces].all(axis=1)                       # (F,P) panels shared by all 3
    fpanel = np.where(common.any(1), np.argmax(common, 1), np.argmax(member[faces].sum(1), 1))
    only = member.sum(1) == 1
    tri = verts[faces].copy()
    for p in range(len(names)):                              # loop over panels (a handful)
        inner = verts[only & member[:, p]]
        c = inner.mean(0)
        n = np.linalg.svd(inner - c, full_matrices=False)[2][2]
        sel = fpanel == p
        t = tri[sel]
        tri[sel] = t - np.einsum("fkj,j->fk", t - c, n)[..., None] * n
    return tri, fpanel, names


def bench_garmentcode(quick):
    path = EXTERNAL / "garments" / "sample_shirt_longsleeve.obj"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    m = trimesh.load(path, process=False)
    gv, gf = np.asarray(m.vertices), np.asarray(m.faces)
    body = sb.load_default_body()
    # the proxy in its rest A-pose, scaled to the pattern's 1.88 m measurement body and stood
    # on the floor, centred between the front (z = 0.25) and back (z = -0.2) panels
    out0 = body.forward(np.zeros((body.J, 3)), np.zeros(body.B))
    bv = out0.vertices * (1.88 / body.height)
    bv[:, 1] -= bv[:, 1].min()
    bv[:, 2] -= 0.5 * (bv[:, 2].max() + bv[:, 2].min()) - 0.025
    T = 60 if not quick else 15
    seq = BodySequence.static(bv, body.faces, T)
    e, _ = unique_edges(gf)
    L = np.linalg.norm(gv[e[:, 0]] - gv[e[:, 1]], axis=1)
    res = dict(garment=path.name, vertices=int(len(gv)), faces=int(len(gf)), frames=T,
               box_mesh_edge_length_p50_p99_max=[float(np.median(L)), float(np.percentile(L, 99)),
                                                 float(L.max())],
               initial_inside=metrics.interpenetration_ratio(gv, bv, body.faces))
    rt, fpanel, names = pattern_rest_triangles(gv, gf, str(path).replace(".obj", "_vertex_panels.txt"))
    Lp = np.linalg.norm(np.roll(rt, -1, 1) - rt, axis=2)
    res["pattern_edge_length_p50_p99_max"] = [float(np.median(Lp)), float(np.percentile(Lp, 99)),
                                              float(Lp.max())]
    for name, kw in (("rest_is_box_mesh", {}), ("rest_from_panels", dict(rest_triangles=rt))):
        with Clock() as c:
            r = simulate(gv, gf, gv, seq, ClothOptions(), face_piece=fpanel, piece_names=names, **kw)
        x = r.vertices
        res[name] = dict(wall_s=c.wall, cpu_s=c.cpu,
                         final_interpenetration=metrics.interpenetration_ratio(x, bv, body.faces),
                         solver_mean_abs_strain=float(r.stats["mean_abs_strain"][-1]),
                         solver_max_strain=float(r.stats["max_strain"][-1]),
                         max_speed_last=float(r.stats["max_speed"][-1]),
                         y_range_before=[float(gv[:, 1].min()), float(gv[:, 1].max())],
                         y_range_after=[float(x[:, 1].min()), float(x[:, 1].max())],
                         z_range_after=[float(x[:, 2].min()), float(x[:, 2].max())])
        np.savez_compressed(ROOT / "bench" / "results" / f"cloth_garmentcode_{name}.npz",
                            garment=x.astype(np.float32), faces=gf, body=bv.astype(np.float32),
                            body_faces=body.faces)
    return res


# ----------------------------------------------------------------------------- C reference
def bench_c_reference(quick):
    """Our NumPy stretch kernels beside the C reference of the same XPBD Jacobi sweep, one run."""
    cc = shutil.which("cc")
    if cc is None:
        return {"skipped": "no system C compiler (cc) found: C reference not measured"}
    v, f = grid_sheet(100, 1.0)
    N = len(v)
    e, _ = unique_edges(f)
    L = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    x = v + np.random.default_rng(0).normal(scale=1e-3, size=v.shape)
    at, ac, h2, passes = np.full(len(e), 1e-8), np.full(len(e), 1e-6), 1e-5, 50 if quick else 200
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "jacobi_stretch")
        subprocess.run([cc, "-O3", "-march=native", "-o", exe, str(ROOT / "bench" / "ref" / "jacobi_stretch.c"),
                        "-lm"], check=True, capture_output=True)
        payload = (np.array([N, len(e), passes], np.int32).tobytes() + np.array([h2, 1.5]).tobytes()
                   + x.tobytes() + np.ones(N).tobytes() + e.astype(np.int32).tobytes()
                   + L.tobytes() + at.tobytes() + ac.tobytes())
        out = subprocess.run([exe], input=payload, capture_output=True, check=True).stdout.split()
    c_s, c_sum = float(out[0]), float(out[1])
    S = StretchSet(e, L, at, ac, N, "jacobi", 1.5)
    S.prepare(np.ones(N))
    xx = x.copy()
    with Clock() as c:
        S.project(xx, h2, passes)
    res = dict(constraints=int(len(e)), passes=passes,
               c_projections_per_s=len(e) * passes / c_s,
               numpy_jacobi_projections_per_s=len(e) * passes / c.cpu,
               same_result=bool(abs(float(xx.sum()) - c_sum) < 1e-6 * max(1.0, abs(c_sum))))
    G = StretchSet(e, L, at, ac, N, "gauss_seidel")
    G.prepare(np.ones(N))
    xg = x.copy()
    with Clock() as c:
        for _ in range(passes // 4):
            G.begin_substep()
            G.project(xg, h2, 4)
    res["numpy_gauss_seidel_projections_per_s"] = len(e) * 4 * (passes // 4) / c.cpu
    res["numpy_jacobi_share_of_c"] = res["numpy_jacobi_projections_per_s"] / res["c_projections_per_s"]
    return res


# ----------------------------------------------------------------------------- captured scenes
SCENE_PAIRS = ("demo", "shorts_gr3", "shirt_gr2")
REGRESSION = 0.10          # fail when new is this much worse than old (relative) ...
FLOOR = dict(mean_abs_strain=2e-4, p95_abs_strain=1e-3, interpenetration=5e-4, clipping_faces=5e-4)
                           # ... and worse by more than this (absolute: noise-level differences)
RESIZE_PERTURB = (1.03, 1.07, 1.10)   # resize scenes are also judged at these sizes: a re-settle
                           # is chaotic at the level of a few faces, so one size alone is noise


def run_scene(tree: Path, scene: Path, overrides: dict | None = None) -> dict:
    """One solver run on a captured scene in a subprocess importing sdk from ``tree``."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "r.npz")
        env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        subprocess.run([sys.executable, str(ROOT / "bench" / "cloth_scene_run.py"), str(scene), out,
                        json.dumps(overrides or {})], env=env, check=True, cwd=tmp)
        z = np.load(out)
        return dict(vertices=z["vertices"], cpu_s=float(z["cpu_s"]), wall_s=float(z["wall_s"]),
                    substeps=int(z["substeps"].sum()), timings=json.loads(str(z["timings"])),
                    projections_per_s=float(z["projections_per_s"]))


def scene_quality(scene: Path, x: np.ndarray) -> dict:
    """Strain against the solver's rest lengths (scaled, pattern rest for box meshes), share of
    vertices inside the final collider (the character mesh when there is one), and clipping
    faces (share of garment triangles with a sample point inside, sdk.metrics); the same code
    judges every version's output."""
    import pickle
    from sdk.solve.cloth import build_model
    with open(scene, "rb") as fh:
        args, kw = pickle.load(fh)
    m = build_model(*args, **kw)
    s = np.abs(m.garment.stretch.strain(x))
    seq = m.body
    bv, bf = ((seq.character_vertices, seq.character_faces) if seq.character_frames
              else (seq.vertices[-1], seq.faces))
    from sdk.geometry import InsideTester
    key = (str(scene), len(bv))
    if key not in _TESTERS:
        _TESTERS[key] = InsideTester.build(bv, bf)
    inside = _TESTERS[key]
    return dict(mean_abs_strain=float(s.mean()), p95_abs_strain=float(np.percentile(s, 95)),
                interpenetration=metrics.interpenetration_ratio(x, bv, bf, index=inside),
                clipping_faces=metrics.clipping_faces(x, m.faces, inside))


_TESTERS: dict = {}         # inside tester per scene's final collider, built once


def scene_pbd(scene: Path) -> dict:
    """The simplest alternative on the same inputs: plain PBD on the proxy sequence."""
    import pickle
    with open(scene, "rb") as fh:
        args, kw = pickle.load(fh)
    x0, faces, rest, seq = args[:4]
    with Clock() as c:
        x = baseline_pbd(np.asarray(x0, float), np.asarray(faces), np.asarray(rest, float), seq)
    return dict(vertices=x, cpu_s=c.cpu, wall_s=c.wall, substeps=seq.n_frames)


def ensure_scenes(folder: Path, quick: bool) -> list[Path]:
    pairs = SCENE_PAIRS[:1] if quick else SCENE_PAIRS
    want = [folder / f"{p}{suffix}.pkl" for p in pairs for suffix in ("", "_resize")]
    missing = sorted({p.name.replace("_resize", "").replace(".pkl", "") for p in want if not p.exists()})
    if missing:
        subprocess.run([sys.executable, str(ROOT / "bench" / "cloth_capture.py"), str(folder),
                        "--pairs", ",".join(missing)], check=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    lost = [str(p) for p in want if not p.exists()]
    if lost:
        raise SystemExit(f"scene capture produced no {lost}")
    return want


def bench_scenes(folder: Path, old_rev: str, quick: bool) -> dict:
    old = old_tree(old_rev)
    rows, failures = {}, []
    for scene in ensure_scenes(folder, quick):
        runs = {"old": run_scene(old, scene), "new": run_scene(ROOT, scene)}
        if not quick:                          # again, interleaved: the best of two per version
            for k, tree in (("old", old), ("new", ROOT)):
                again = run_scene(tree, scene)
                runs[k]["cpu_s"] = min(runs[k]["cpu_s"], again["cpu_s"])
        runs["plain_pbd"] = scene_pbd(scene)
        row = {}
        for k, r in runs.items():
            row[k] = dict(cpu_s=r["cpu_s"], wall_s=r["wall_s"], substeps=r["substeps"],
                          **scene_quality(scene, r.pop("vertices")),
                          **({"timings": r["timings"], "projections_per_s": r["projections_per_s"]}
                             if "timings" in r else {}))
        row["speedup_cpu"] = row["old"]["cpu_s"] / row["new"]["cpu_s"]
        judged = {k: [row[k]] for k in ("old", "new")}
        if scene.stem.endswith("_resize") and not quick:
            for f in RESIZE_PERTURB:
                for k, tree in (("old", old), ("new", ROOT)):
                    judged[k].append(scene_quality(scene, run_scene(tree, scene, {"resize": f})["vertices"]))
            row["mean_over_sizes"] = {k: {m: float(np.mean([q[m] for q in qs])) for m in FLOOR}
                                      for k, qs in judged.items()}
            row["sizes"] = [None, *RESIZE_PERTURB]
        ref = row.get("mean_over_sizes", row)
        for mname, floor in FLOOR.items():
            if mname in row["new"]:
                a, b = ref["old"][mname], ref["new"][mname]
                if b > a * (1 + REGRESSION) and b - a > floor:
                    failures.append(f"{scene.stem}: {mname} {a:.4g} -> {b:.4g}")
        rows[scene.stem] = row
    return dict(old_rev=old_rev, old_tree=str(old), rows=rows, regressions=failures)


def print_scenes(res: dict) -> None:
    print(f"\ncaptured pipeline scenes: old = {res['old_rev']} vs new (this tree), same run, one core, CPU s")
    print(f"{'scene':20s} {'solver':10s} {'cpu s':>7s} {'substeps':>9s} {'|strain|':>9s} {'p95':>7s} "
          f"{'interpen':>9s} {'clip':>7s}")
    for name, row in res["rows"].items():
        for k in ("old", "new", "plain_pbd"):
            r = row[k]
            print(f"{name:20s} {k:10s} {r['cpu_s']:7.2f} {r['substeps']:9d} {r['mean_abs_strain']:9.4f} "
                  f"{r['p95_abs_strain']:7.3f} {r['interpenetration']:9.4f} "
                  f"{r['clipping_faces']:7.4f}")
        print(f"{name:20s} speed-up old/new {row['speedup_cpu']:.2f}x")
        for k, m in row.get("mean_over_sizes", {}).items():
            print(f"{name:20s} {k:3s} mean over sizes {row['sizes'][1:]} and the captured one: "
                  f"|strain| {m['mean_abs_strain']:.4f}  p95 {m['p95_abs_strain']:.3f}  "
                  f"interpen {m['interpenetration']:.4f}  clip {m['clipping_faces']:.4f}")
    for f in res["regressions"]:
        print("REGRESSION:", f)


SECTIONS = ("garment", "solvers", "scaling", "kernels", "c_reference", "robot", "garmentcode", "scenes")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller scaling/solver/scene sections")
    ap.add_argument("--sections", default=",".join(SECTIONS), help="comma-separated subset of " + ",".join(SECTIONS))
    ap.add_argument("--old-rev", default=BASE_REV, help="previous version of the solver for the scenes section")
    ap.add_argument("--scenes", default=os.path.join(tempfile.gettempdir(), "luiviton-cloth-scenes"),
                    help="captured scene folder (captured when missing)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    want = a.sections.split(",")
    bad = set(want) - set(SECTIONS)
    if bad:
        raise SystemExit(f"unknown sections {sorted(bad)}; known: {SECTIONS}")
    if a.out is None:
        tag = "" if set(want) == set(SECTIONS) else "_" + "_".join(want)
        a.out = str(ROOT / "bench" / "results" / f"cloth{'_quick' if a.quick else ''}{tag}.json")
    res = dict(machine=dict(python=platform.python_version(), numpy=np.__version__,
                            cpu_count=os.cpu_count(), load_avg=os.getloadavg()))
    t0 = time.perf_counter()
    ctx = None
    if "garment" in want or "solvers" in want:
        res["garment"], ctx = bench_garment(a.quick)
    if "solvers" in want:
        res["solvers"] = bench_solvers(ctx, a.quick)
    if "scaling" in want:
        res["scaling"] = bench_scaling(a.quick)
    if "kernels" in want:
        res["kernels"] = bench_kernels()
    if "c_reference" in want:
        res["c_reference"] = bench_c_reference(a.quick)
    if "robot" in want:
        res["robot"] = bench_robot(a.quick)
    if "garmentcode" in want:
        res["garmentcode"] = bench_garmentcode(a.quick)
    if "scenes" in want:
        res["scenes"] = bench_scenes(Path(a.scenes), a.old_rev, a.quick)
    res["total_wall_s"] = time.perf_counter() - t0
    res["machine"]["load_avg_end"] = os.getloadavg()

    if "garment" in res:
        g = res["garment"]
        print(f"\n10k garment, {g['n_vertices']} vertices, {g['n_frames']} frames "
              f"(initial interpenetration {g['initial_interpenetration']:.4f})")
        print(f"{'method':44s} {'wall s':>7s} {'cpu s':>7s} {'interpen':>9s} {'|strain|':>9s} {'p95':>7s}")
        for k, r in {**g["rows"], **res.get("solvers", {})}.items():
            print(f"{k:44s} {r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['interpenetration']:9.4f} "
                  f"{r['mean_abs_strain']:9.4f} {r['p95_abs_strain']:7.3f}")
        print(f"projections/s inside the solver: {g['rows']['ours_gauss_seidel']['projections_per_s']:.3g}")
    if "scaling" in res:
        print("\nscaling (sheet on sphere, 10 frames, default options)")
        print(f"{'vertices':>9s} {'cpu s':>7s} {'cpu/frame s':>12s} {'ms/substep':>11s}")
        for n, r in res["scaling"].items():
            print(f"{n:>9s} {r['cpu_s']:7.1f} {r['cpu_per_frame_s']:12.3f} {r['cpu_per_substep_ms']:11.1f}")
    if "kernels" in res:
        print("\nkernels (10k-vertex grid)")
        for k, r in res["kernels"].items():
            print(f"  {k:32s} " + ", ".join(f"{a}={b:.3g}" for a, b in r.items()))
    if "c_reference" in res:
        print("\nstretch kernel beside the C reference (same XPBD Jacobi sweep, 10k grid):",
              json.dumps(res["c_reference"], default=float))
    for k in ("robot", "garmentcode"):
        if k in res:
            print(f"\n{k}:", json.dumps(res[k], indent=None))
    if "scenes" in res:
        print_scenes(res["scenes"])
    write_result(a.out, res, "cloth", indent=2)
    print(f"\nwrote {a.out}")
    if res.get("scenes", {}).get("regressions"):
        sys.exit(1)


if __name__ == "__main__":
    main()
