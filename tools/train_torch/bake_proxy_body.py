"""Bake the open default proxy body from Anny into ``sdk/models/proxy_body.npz`` (NumPy only).

Recipe (measured in ../shared/notes/proxy-body-from-anny.md):
  * topology ``anny-noeyes-notongue`` (13,348 vertices, one closed genus-0 surface, per-corner UVs);
  * the 104-bone ``anny`` rig grouped into SMPL's 24-joint tree (weights summed per group,
    joints at the head of the group's first bone or at a mean of heads);
  * exact joint blendshapes (bone heads are linear in Anny's 136 compact coefficients);
  * PCA in the 136-dim coefficient space over WHO-calibrated adults (SimpleShapeDistribution,
    18-80 y), vertex metric, betas scaled to N(0,1) over the population;
  * Anny's Z-up / -Y-facing frame rotated to y-up / +z-facing, origin at the mean pelvis joint.

Needs the training venv (torch + anny==0.6.2); writes nothing but the output file.

    ANNY_CACHE_DIR=/work/main/.cache/anny OMP_NUM_THREADS=1 \
    /work/main/.venv-train/bin/python tools/train_torch/bake_proxy_body.py \
        --out sdk/models/proxy_body.npz --k 20 --seed 0

Deterministic for a given seed (torch CPU sampling). Prints the held-out errors it stores in
``meta_json``.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

from sdk.body.model import BodyModel  # noqa: E402
from sdk.body.phenotype import phenotype_products  # noqa: E402
from sdk.body.schema import SCHEMA_VERSION, check_body_arrays  # noqa: E402

# Anny (x, y, z) -> ours (x, z, -y): -90 deg about X, det +1.
ROT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

SMPL_NAMES = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
              "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
              "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
              "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand"]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


def smpl_groups(bone_labels: list[str]):
    """(group index per bone (104,), joint-position matrix S (24,104)).

    Each Anny bone belongs to exactly one SMPL joint; the joint sits at the head of the group's
    first bone, except the feet (mean of the toe*-1 heads) and hands (mean of finger2..5-1 heads)."""
    def side_groups(s, L):
        return {
            f"upperleg01.{s}": L["hip"], f"upperleg02.{s}": L["hip"],
            f"lowerleg01.{s}": L["knee"], f"lowerleg02.{s}": L["knee"],
            f"foot.{s}": L["ankle"],
            f"clavicle.{s}": L["collar"], f"shoulder01.{s}": L["collar"],
            f"upperarm01.{s}": L["shoulder"], f"upperarm02.{s}": L["shoulder"],
            f"lowerarm01.{s}": L["elbow"], f"lowerarm02.{s}": L["elbow"],
            f"wrist.{s}": L["wrist"],
            **{f"metacarpal{i}.{s}": L["wrist"] for i in range(1, 5)},
            f"pelvis.{s}": 0,
        }
    left = dict(hip=1, knee=4, ankle=7, foot=10, collar=13, shoulder=16, elbow=18, wrist=20, hand=22)
    right = dict(hip=2, knee=5, ankle=8, foot=11, collar=14, shoulder=17, elbow=19, wrist=21, hand=23)
    fixed = {"root": 0, "spine05": 0, "spine04": 3, "spine03": 3, "spine02": 6, "spine01": 9,
             "neck01": 12, "neck02": 12, "neck03": 12, "head": 15, "eye.L": 15, "eye.R": 15,
             **side_groups("L", left), **side_groups("R", right)}
    group = np.full(len(bone_labels), -1)
    for b, name in enumerate(bone_labels):
        if name in fixed:
            group[b] = fixed[name]
        elif name.startswith("toe"):
            group[b] = left["foot"] if name.endswith(".L") else right["foot"]
        elif name.startswith("finger"):
            group[b] = left["hand"] if name.endswith(".L") else right["hand"]
    if np.any(group < 0):
        raise RuntimeError(f"unmapped bones: {[bone_labels[i] for i in np.where(group < 0)[0]]}")
    S = np.zeros((24, len(bone_labels)))
    for j in range(24):
        members = [b for b in range(len(bone_labels)) if group[b] == j]
        if j in (10, 11):
            heads = [b for b in members if bone_labels[b].split(".")[0].endswith("-1")]
        elif j in (22, 23):
            heads = [b for b in members if bone_labels[b].split(".")[0] in
                     ("finger2-1", "finger3-1", "finger4-1", "finger5-1")]
        else:
            heads = [members[0]]       # bones are listed parents first
        S[j, heads] = 1.0 / len(heads)
    return group, S


def check_tree(bone_parents, group, S):
    """The grouped tree must be SMPL's: each group's first bone hangs below the parent group."""
    for j in range(1, 24):
        first = int(np.argmax(group == j))
        pg = group[bone_parents[first]]
        if pg != SMPL_PARENTS[j]:
            raise RuntimeError(f"group {SMPL_NAMES[j]}: parent group {pg}, SMPL wants {SMPL_PARENTS[j]}")


def per_vertex_err(a, b):
    return np.linalg.norm(a - b, axis=-1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "sdk/models/proxy_body.npz"))
    ap.add_argument("--k", type=int, default=20, help="shape components to ship")
    ap.add_argument("--n-train", type=int, default=2000)
    ap.add_argument("--n-test", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import torch
    import anny
    from anny.anthropometry import BASE_MESH_WAIST_VERTICES
    from anny.models.model_data import PHENOTYPE_VARIATIONS
    from anny.models.rigged_model import RiggedModelWithLinearBlendShapes
    from anny.paths import get_anny_root_dir
    from anny.shape_distribution import SimpleShapeDistribution

    t0 = time.time()
    torch.manual_seed(args.seed)
    m = anny.Anny(topology="anny-noeyes-notongue", rig="anny", local_changes="none").to(torch.float64)
    assert not m.local_change_labels and not m.facial_action_labels
    labels = list(m.phenotype_labels)
    V = m.template_vertices.shape[0]
    nb = len(m.bone_labels)
    print(f"anny {anny.__version__}: V={V}, bones={nb}, phenotypes={labels} ({time.time()-t0:.1f}s)")

    # ---- population sample and exact coefficients ------------------------------------------
    dist = SimpleShapeDistribution(m, torch.distributions.Uniform(
        torch.tensor(18.0, dtype=torch.float64), torch.tensor(80.0, dtype=torch.float64)))
    N = args.n_train + args.n_test
    _, kw = dist.sample(N)
    P = torch.stack([kw[k] for k in labels], dim=1)
    empty = torch.zeros((N, 0), dtype=torch.float64)
    with torch.no_grad():
        C = m._get_phenotype_blendshape_coefficients(P, empty, empty).numpy()   # (N,136)
    P = P.numpy()
    Ctr, Cte = C[: args.n_train], C[args.n_train:]

    # ---- arrays in our frame -----------------------------------------------------------------
    T = m.template_vertices.numpy() @ ROT.T                          # (V,3)
    Bs = m.blendshapes.numpy() @ ROT.T                               # (136,V,3)
    Th = m.template_bone_heads.numpy() @ ROT.T                       # (104,3)
    Bh = m.bone_heads_blendshapes.numpy() @ ROT.T                    # (136,104,3)
    nC = Bs.shape[0]
    group, S = smpl_groups(m.bone_labels)
    check_tree(m.bone_parents, group, S)
    Jt_raw = S @ Th                                                  # (24,3)
    Bj = np.einsum("jb,abc->ajc", S, Bh)                             # (136,24,3)

    # dense 104-bone weights -> 24 groups
    wi = m.vertex_bone_weights.numpy()
    ii = m.vertex_bone_indices.numpy()
    W104 = np.zeros((V, nb))
    np.add.at(W104, (np.repeat(np.arange(V), ii.shape[1]), ii.reshape(-1)), wi.reshape(-1))
    G = np.zeros((24, nb))
    G[group, np.arange(nb)] = 1.0
    W24 = W104 @ G.T
    W24 /= W24.sum(1, keepdims=True)

    # ---- PCA in coefficient space (exact, vertex metric) -------------------------------------
    Bf = Bs.reshape(nC, -1)                                          # (136,3V)
    M = Bf @ Bf.T                                                    # (136,136)
    cbar = Ctr.mean(0)
    Sig = np.cov(Ctr.T, bias=True)
    ev, Q = np.linalg.eigh(Sig)
    L = Q * np.sqrt(np.clip(ev, 0, None))                            # Sig = L L^T
    Kmat = L.T @ M @ L
    lam, U = np.linalg.eigh(Kmat)
    order = np.argsort(lam)[::-1]
    lam, U = lam[order], U[:, order]
    Acoef = L @ U                                                    # (136,136) directions, col k
    total_var = lam.sum()

    def betas_of(Cs, k):
        return (Cs - cbar) @ M @ Acoef[:, :k] / lam[:k]

    # held-out errors, vertices and joints
    Xte = (Cte - cbar) @ Bf                                           # exact deviations
    Jte = np.einsum("na,ajc->njc", Cte - cbar, Bj)
    errors = {}
    for k in sorted({6, 10, 12, 16, 20, 24, 30, args.k}):
        bt = betas_of(Cte, k)
        Xh = bt @ (Acoef[:, :k].T @ Bf)
        Jh = np.einsum("nk,ajc,ak->njc", bt, Bj, Acoef[:, :k])
        e = per_vertex_err(Xte.reshape(len(Cte), V, 3), Xh.reshape(len(Cte), V, 3))
        ej = per_vertex_err(Jte, Jh)
        errors[k] = dict(cum_var=float(lam[:k].sum() / total_var),
                         mean_mm=float(e.mean() * 1e3), p99_mm=float(np.percentile(e, 99) * 1e3),
                         max_mm=float(e.max() * 1e3),
                         joint_mean_mm=float(ej.mean() * 1e3), joint_max_mm=float(ej.max() * 1e3))
        print(f"  k={k:2d}: cumvar {errors[k]['cum_var']:.6f}  verts mean/p99/max "
              f"{errors[k]['mean_mm']:.3f}/{errors[k]['p99_mm']:.2f}/{errors[k]['max_mm']:.2f} mm"
              f"  joints mean/max {errors[k]['joint_mean_mm']:.3f}/{errors[k]['joint_max_mm']:.2f} mm")

    k = args.k
    A = Acoef[:, :k]
    shapedirs = np.einsum("avc,ak->vck", Bs, A)                      # (V,3,k)
    J_shapedirs = np.einsum("ajc,ak->jck", Bj, A)                    # (24,3,k)
    v_mean = T + np.einsum("a,avc->vc", cbar, Bs)
    J_mean = Jt_raw + np.einsum("a,ajc->jc", cbar, Bj)
    origin = J_mean[0].copy()
    v_template = v_mean - origin
    J_template = J_mean - origin

    # sole height: constant over the population?
    ymin_tr = (T[None, :, 1] + (Ctr[:200] @ Bs[:, :, 1])).min(1) - origin[1]
    floor_y = float(v_template[:, 1].min())
    print(f"  floor_y {floor_y:.4f} m; over 200 samples min y in [{ymin_tr.min():.4f}, {ymin_tr.max():.4f}]")

    # phenotype sliders: C = products @ proj; beta = (C - cbar) M A / lam
    proj = m.phenotype_blendshape_projection.numpy()                # (624,136)
    mask = m.stacked_phenotype_blend_shapes_mask.numpy()            # (624,26)
    pheno_to_beta = proj @ M @ A / lam[:k]
    pheno_beta_offset = -(cbar @ M @ A) / lam[:k]
    var_feature, var_hat = [], []
    anchors = {k2: v2.numpy() for k2, v2 in m._make_phenotype_anchors().items()}
    for feat, names in PHENOTYPE_VARIATIONS.items():
        for i, _ in enumerate(names):
            var_feature.append(feat)
            if feat == "race":
                var_hat.append([np.nan, np.nan, np.nan])
                continue
            a = anchors[feat]
            var_hat.append([a[i - 1] if i > 0 else np.nan, a[i], a[i + 1] if i + 1 < len(a) else np.nan])
    var_feature = np.array(var_feature)
    var_hat = np.array(var_hat, dtype=np.float64)
    extras_tmp = dict(pheno_variation_feature=var_feature, pheno_variation_hat=var_hat, pheno_mask=mask)
    prods = phenotype_products({lab: P[:, i] for i, lab in enumerate(labels)}, extras_tmp)
    C_np = prods @ proj
    slider_err = float(np.abs(C_np - C).max())
    print(f"  NumPy hat weights vs Anny coefficients: max |diff| {slider_err:.2e}")
    assert slider_err < 1e-9, "NumPy phenotype map disagrees with Anny"
    n_check = 16
    check_params = P[args.n_train: args.n_train + n_check]
    check_betas = betas_of(Cte[:n_check], k)

    # ---- extras ------------------------------------------------------------------------------
    faces = m.faces.numpy().astype(np.int64)
    fuv_full = m.face_texture_coordinate_indices.numpy()
    used = np.unique(fuv_full)
    remap = np.full(m.texture_coordinates.shape[0], -1)
    remap[used] = np.arange(len(used))
    uv = m.texture_coordinates.numpy()[used]
    faces_uv = remap[fuv_full]

    base = m.base_mesh_vertex_indices.numpy()
    inv = {int(b): i for i, b in enumerate(base)}
    root = get_anny_root_dir()
    mirror_hm = {}
    for line in open(root / "data/mpfb2/mesh_metadata/hm08.mirror"):
        parts = line.split()
        if len(parts) >= 2:
            mirror_hm[int(parts[0])] = int(parts[1])
    mirror = np.array([inv[mirror_hm[int(b)]] for b in base])
    from scipy.spatial import cKDTree
    nn = cKDTree(v_template).query(v_template * np.array([-1.0, 1.0, 1.0]))[1]
    mirror_agree = float((nn == mirror).mean())
    mirror_err = float(np.abs(v_template[mirror] * [-1, 1, 1] - v_template).max())
    print(f"  mirror: agrees with NN x-mirror on {mirror_agree*100:.2f}% ; max |x-mirror error| {mirror_err*1e3:.3f} mm")

    import PIL.Image
    import yaml
    seg = np.asarray(PIL.Image.open(root / "data/segmentation/body_parts_segmentation.png").convert("RGB"))
    colors = yaml.safe_load(open(root / "data/segmentation/body_parts_segmentation.yaml"))["colors"]
    region_names = list(colors.keys())
    tc = m.texture_coordinates.numpy()[fuv_full].mean(1)
    uu = np.clip(np.round(tc[:, 0] * seg.shape[1]).astype(int), 0, seg.shape[1] - 1)
    vv = np.clip(np.round((1 - tc[:, 1]) * seg.shape[0]).astype(int), 0, seg.shape[0] - 1)
    fcol = seg[vv, uu]
    face_region = np.zeros(len(faces), dtype=np.uint8)
    unmatched = np.ones(len(faces), dtype=bool)
    for r, name in enumerate(region_names):
        hit = np.all(fcol == np.asarray(colors[name]), axis=-1)
        face_region[hit] = r
        unmatched &= ~hit
    print(f"  face regions: {dict(zip(region_names, np.bincount(face_region, minlength=len(region_names)).tolist()))}"
          f"; unmatched colours {int(unmatched.sum())} (-> body)")

    kp = torch.load(root / "data/keypoints/coco.pth", weights_only=True, map_location="cpu")
    kp_names = list(kp.keys())
    indptr, kidx, kw_ = [0], [], []
    kp_kept = {}
    for name in kp_names:
        w = kp[name].numpy().astype(np.float64)[base]
        kp_kept[name] = float(w.sum())
        nz = np.where(np.abs(w) > 1e-6)[0]
        w = w[nz] / w[nz].sum()
        kidx.append(nz)
        kw_.append(w)
        indptr.append(indptr[-1] + len(nz))
    kidx, kw_ = np.concatenate(kidx), np.concatenate(kw_)
    low = {n: round(v, 3) for n, v in kp_kept.items() if v < 0.99}
    print(f"  keypoints: {len(kp_names)}, nnz {len(kidx)}; renormalised (kept weight < 0.99): {low}")

    waist = np.array([inv[i] for i in BASE_MESH_WAIST_VERTICES])
    part24 = np.argmax(W24, axis=1).astype(np.uint8)
    height = float(v_template[:, 1].max() - v_template[:, 1].min())
    shape_std = np.sqrt(lam[:k] / V)                                 # RMS per-vertex displacement

    # ---- verification against Anny (rest shape through the sliders, and LBS) ----------------
    body = BodyModel(v_template=v_template, shapedirs=shapedirs, J_template=J_template,
                     J_shapedirs=J_shapedirs, weights=W24, parents=SMPL_PARENTS, faces=faces,
                     source="bake")
    slider_b = prods[args.n_train:] @ pheno_to_beta + pheno_beta_offset   # (n_test,k)
    ev_rest, ej_rest = [], []
    Xfull = (T[None] + np.einsum("na,avc->nvc", Cte[:50], Bs)) - origin
    Jfull = (Jt_raw[None] + np.einsum("na,ajc->njc", Cte[:50], Bj)) - origin
    for n in range(50):
        o = body.forward(betas=slider_b[n])
        ev_rest.append(per_vertex_err(o.vertices, Xfull[n]))
        ej_rest.append(per_vertex_err(o.joints, Jfull[n]))
    ev_rest, ej_rest = np.array(ev_rest), np.array(ej_rest)
    print(f"  phenotype -> beta -> rest mesh vs Anny (50 held-out): verts mean/max "
          f"{ev_rest.mean()*1e3:.3f}/{ev_rest.max()*1e3:.2f} mm, joints {ej_rest.mean()*1e3:.3f}/{ej_rest.max()*1e3:.2f} mm")

    # LBS: pose Anny with each group's bones moving rigidly with our joint transform ('world').
    rng = np.random.default_rng(args.seed)
    lbs_err = []
    for n in range(3):
        c = torch.from_numpy(Cte[n: n + 1])
        exact = BodyModel(v_template=Xfull[n], shapedirs=np.zeros((V, 3, 1)), J_template=Jfull[n],
                          J_shapedirs=np.zeros((24, 3, 1)), weights=W24, parents=SMPL_PARENTS,
                          faces=faces, source="bake-exact")
        pose = rng.normal(scale=0.35, size=(24, 3))
        o = exact.forward(pose=pose)
        Aff = np.eye(4); Aff[:3, :3] = ROT; Aff[:3, 3] = -origin           # anny -> ours
        Ainv = np.linalg.inv(Aff)
        Ganny = Ainv[None] @ o.transforms @ Aff[None]                      # (24,4,4)
        with torch.no_grad():
            rest = m.get_rest_model(c)["rest_bone_poses"][0].numpy()       # (104,4,4)
            D = Ganny[group] @ rest
            outa = RiggedModelWithLinearBlendShapes.forward(
                m, torch.from_numpy(D[None]), c, pose_parameterization="world")
        va = outa["vertices"][0].numpy() @ ROT.T - origin
        lbs_err.append(per_vertex_err(va, o.vertices).max())
    lbs_err = float(max(lbs_err))
    print(f"  24-joint LBS vs Anny posed ('world', 3 random poses): max {lbs_err*1e3:.6f} mm")

    meta = dict(
        schema_version=SCHEMA_VERSION,
        name="luiviton-proxy-body",
        source="anny 0.6.2 (pip), topology anny-noeyes-notongue, rig anny (104 bones) grouped "
               "into SMPL's 24-joint tree, local_changes none, phenotypes default",
        licence="Apache-2.0 (see LICENSE-anny). Derived from Anny, Copyright (C) 2025 NAVER "
                "Corporation, Apache-2.0; modified: PCA re-basis, joint merging, coordinate "
                "change, subsetting. MakeHuman/MPFB2 assets CC0 1.0.",
        versions=dict(anny=anny.__version__, torch=torch.__version__, numpy=np.__version__),
        conventions="metres, y-up, facing +z, +x = character's left; rest = Anny A-pose; "
                    "identity pose = rest pose; origin = mean-body pelvis joint",
        population=f"SimpleShapeDistribution, morphological age Uniform(18,80), "
                   f"{args.n_train} train / {args.n_test} held-out, seed {args.seed}",
        k=k, pca_errors_heldout={str(kk): v for kk, v in errors.items()},
        slider_rest_error_mm=dict(verts_mean=float(ev_rest.mean() * 1e3), verts_max=float(ev_rest.max() * 1e3),
                                  joints_mean=float(ej_rest.mean() * 1e3), joints_max=float(ej_rest.max() * 1e3)),
        lbs_vs_anny_max_mm=lbs_err * 1e3,
        mirror_agrees_with_nn=mirror_agree, mirror_max_error_mm=mirror_err * 1e3,
        floor_y_range_over_samples=[float(ymin_tr.min()), float(ymin_tr.max())],
        keypoints_renormalised=low, cavities="kept (eye sockets and mouth cavity are inside the surface)",
        joint_groups={SMPL_NAMES[j]: [m.bone_labels[b] for b in np.where(group == j)[0]] for j in range(24)},
        bake_seconds=None,
    )
    arrays = dict(
        v_template=v_template.astype(np.float32), canonical=v_template.astype(np.float32),
        shapedirs=shapedirs.astype(np.float32), J_template=J_template, J_shapedirs=J_shapedirs,
        weights=W24.astype(np.float32), parents=np.array(SMPL_PARENTS, dtype=np.int32),
        joint_names=np.array(SMPL_NAMES), faces=faces.astype(np.int32), uv=uv.astype(np.float32),
        faces_uv=faces_uv.astype(np.int32), vertex_part24=part24, face_region=face_region,
        region_names=np.array(region_names), mirror=mirror.astype(np.int32),
        waist_loop=waist.astype(np.int32), base_mesh_vertex_indices=base.astype(np.int32),
        keypoint_indptr=np.array(indptr, dtype=np.int32), keypoint_indices=kidx.astype(np.int32),
        keypoint_weights=kw_.astype(np.float32), keypoint_names=np.array(kp_names),
        pheno_labels=np.array(labels), pheno_variation_feature=var_feature,
        pheno_variation_hat=var_hat, pheno_mask=mask.astype(np.uint8),
        pheno_to_beta=pheno_to_beta, pheno_beta_offset=pheno_beta_offset,
        pheno_check_params=check_params, pheno_check_betas=check_betas,
        explained_variance=lam[:k] / total_var, shape_std_m=shape_std,
        floor_y=np.float64(floor_y), origin_offset=origin, height=np.float64(height),
    )
    meta["bake_seconds"] = round(time.time() - t0, 1)
    arrays["meta_json"] = np.array(json.dumps(meta, indent=1))
    sizes = check_body_arrays(arrays, "bake output")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, out)
    print(f"wrote {out} ({out.stat().st_size/1e6:.2f} MB) sizes={sizes} height={height:.3f} m "
          f"in {time.time()-t0:.1f}s")


if __name__ == "__main__":
    main()
