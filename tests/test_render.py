"""Renderer and unprojection: GL buffers against an exact CPU ray cast.

trimesh.ray needs rtree (not a runtime dependency), so the reference is a brute-force
Moller-Trumbore ray cast over all triangles, vectorised.
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sdk.errors import InvalidMeshError, RendererUnavailableError
from sdk.render import Renderer, fit_rig, project
from sdk.render.unproject import diffuse_features, sample_vertices, unproject_features


def _scene():
    # sphere partly hidden behind a box: occlusion, depth edges and several components
    s = trimesh.creation.icosphere(2, radius=0.5)
    b = trimesh.creation.box((0.6, 0.3, 0.3))
    b.apply_translation((0.35, -0.2, 0.45))
    return trimesh.util.concatenate([s, b])


def _ray_cast(tris, o, d):
    """First hit of each ray: (tri (R,) -1 for a miss, point (R,3))."""
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    best_t = np.full(len(o), np.inf)
    best = -np.ones(len(o), np.int64)
    for a in range(0, len(o), 512):
        oo, dd = o[a:a + 512, None], d[a:a + 512, None]
        pv = np.cross(dd, e2[None])
        det = (e1[None] * pv).sum(-1)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = oo - tris[None, :, 0]
        u = (tv * pv).sum(-1) * inv
        qv = np.cross(tv, e1[None])
        v = (dd * qv).sum(-1) * inv
        t = (e2[None] * qv).sum(-1) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(hit, t, np.inf)
        j = t.argmin(1)
        tj = t[np.arange(len(j)), j]
        best_t[a:a + 512] = tj
        best[a:a + 512] = np.where(np.isfinite(tj), j, -1)
    pts = o + d * np.where(np.isfinite(best_t), best_t, 0.0)[:, None]
    return best, pts


def _rays(cams, k, h, w):
    rows, cols = np.mgrid[0:h, 0:w]
    ndc = np.stack([(cols + 0.5) / w * 2 - 1, 1 - (rows + 0.5) / h * 2], -1).reshape(-1, 2)
    inv_p = np.linalg.inv(cams.proj[k])
    inv_v = np.linalg.inv(cams.view[k])
    near = np.c_[ndc, -np.ones(len(ndc)), np.ones(len(ndc))] @ inv_p.T
    far = np.c_[ndc, np.ones(len(ndc)), np.ones(len(ndc))] @ inv_p.T
    near = (near[:, :3] / near[:, 3:]) @ inv_v[:3, :3].T + inv_v[:3, 3]
    far = (far[:, :3] / far[:, 3:]) @ inv_v[:3, :3].T + inv_v[:3, 3]
    d = far - near
    return near, d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("ortho", [True, False])
def test_buffers_match_ray_cast(renderer, ortho):
    m = _scene()
    h = w = 64
    cams = fit_rig(m.vertices, 3, (0.0, 35.0), orthographic_proj=ortho, azimuth_offset_deg=20)
    g = renderer.render(m.vertices, m.faces, cams, (h, w))
    assert g.depth.shape == (6, h, w) and g.tri_id.dtype == np.int32
    tris = m.vertices[m.faces]
    n_px = n_id = n_fg = 0
    for k in range(len(cams)):
        o, d = _rays(cams, k, h, w)
        ref_id, ref_loc = _ray_cast(tris, o, d)
        gid = g.tri_id[k].ravel()
        n_px += h * w
        n_fg += int(((gid >= 0) == (ref_id >= 0)).sum())
        same = (gid >= 0) & (gid == ref_id)
        n_id += int(same.sum())
        # depth along the viewing axis and the barycentric reconstruction agree with the hit point
        fwd = cams.forward[k]
        ref_depth = (ref_loc[same] - cams.eyes[k]) @ fwd
        assert np.abs(g.depth[k].ravel()[same] - ref_depth).max() < 2e-4
        b = g.bary[k].reshape(-1, 3)[same]
        p = np.einsum("mi,mij->mj", b, m.vertices[m.faces[gid[same]]])
        assert np.abs(p - ref_loc[same]).max() < 2e-4
        # flat normals, turned towards the camera
        fn = m.face_normals[gid[same]] @ cams.view[k][:3, :3].T
        cn = g.normals[k].reshape(-1, 3)[same]
        assert np.abs(np.abs((fn * cn).sum(1)) - 1).max() < 1e-4
        assert (g.depth[k].ravel()[gid < 0] == 0).all()
    assert n_fg / n_px > 0.998
    assert n_id / (g.tri_id >= 0).sum() > 0.99


def test_normals_face_the_camera(renderer):
    m = trimesh.creation.icosphere(2)
    m.faces = m.faces[:, ::-1].copy()  # inverted winding must not matter
    cams = fit_rig(m.vertices, 4, (0.0,), orthographic_proj=True)
    g = renderer.render(m.vertices, m.faces, cams, 48)
    assert (g.normals[g.mask][:, 2] > 0).all()


def test_unprojection_on_sphere(renderer):
    m = trimesh.creation.icosphere(4)  # 2562 vertices
    cams = fit_rig(m.vertices, 8, (-30.0, 30.0), orthographic_proj=True)
    h = 128
    g = renderer.render(m.vertices, m.faces, cams, h)
    # per-pixel feature: the surface point itself; the per-vertex result must be the vertex
    pts = np.einsum("nhwi,nhwij->nhwj", g.bary, m.vertices[m.faces[np.maximum(g.tri_id, 0)]])
    s = sample_vertices(g, cams, m.vertices, m.faces)
    vf = unproject_features(pts, s, m.vertices, m.faces)
    assert vf.seen.mean() > 0.99
    px = 2 * cams.radius / h
    err = np.linalg.norm(vf.features - m.vertices, axis=1)
    assert err[vf.seen].max() < 1.5 * px
    assert err[vf.seen].mean() < 0.5 * px
    # one frontal view: the back half is unseen and filled by diffusion, bounded by the seen values
    front = cams.subset([0])
    s1 = sample_vertices(render=renderer.render(m.vertices, m.faces, front, h), cams=front,
                         vertices=m.vertices, faces=m.faces)
    feat = np.zeros((1, h, h, 1))
    vf1 = unproject_features(feat + 1.0, s1, m.vertices, m.faces)
    assert 0.3 < vf1.seen.mean() < 0.55
    assert np.allclose(vf1.features, 1.0)
    d = front.eyes[0] - front.center
    assert (m.vertices[vf1.seen] @ (d / np.linalg.norm(d)) > -0.05).all()  # only the camera side


def test_diffusion_is_harmonic_and_handles_orphans():
    m = trimesh.creation.icosphere(2)
    far = m.copy()
    far.apply_translation((5, 0, 0))
    both = trimesh.util.concatenate([m, far])
    f = both.vertices[:, 1].copy()
    known = np.zeros(len(f), bool)
    known[: len(m.vertices)] = np.abs(both.vertices[: len(m.vertices), 1]) > 0.5
    out = diffuse_features(np.where(known, f, 0.0), known, both.vertices, both.faces)
    first = slice(0, len(m.vertices))
    assert out[first][known[first]].tolist() == f[first][known[first]].tolist()
    # maximum principle, and the unknown belt interpolates between the two caps
    assert out[first].max() <= f[known].max() + 1e-12 and out[first].min() >= f[known].min() - 1e-12
    belt = ~known[first]
    assert np.corrcoef(out[first][belt], f[first][belt])[0, 1] > 0.9
    # the second sphere has no known vertex: nearest-known copy, all finite
    assert np.isfinite(out).all()


def test_shaded_render(renderer):
    m = trimesh.creation.icosphere(3, radius=0.5)
    b = trimesh.creation.box((0.3, 0.3, 0.3))
    b.apply_translation((0.0, 0.0, 0.6))
    cams = fit_rig(np.r_[m.vertices, b.vertices], 2, (0.0,))
    img = renderer.render_shaded([(m.vertices, m.faces, (1.0, 0.0, 0.0)), (b.vertices, b.faces, (0, 0, 255))],
                                 cams, 64)
    assert img.shape == (2, 64, 64, 3) and img.dtype == np.uint8
    assert (img[:, 0, 0] == 255).all()  # background
    c = img[0, 32, 32].astype(int)  # front view: the blue box is in front of the red sphere
    assert c[2] > 100 and c[0] < 30
    c = img[1, 32, 32].astype(int)  # back view: the sphere hides the box
    assert c[0] > 100 and c[2] < 30


def test_bad_input_is_typed(renderer):
    cams = fit_rig(np.eye(3), 1)
    with pytest.raises(InvalidMeshError, match="out of range"):
        renderer.render(np.eye(3), np.array([[0, 1, 3]]), cams, 8)
    with pytest.raises(InvalidMeshError, match="NaN"):
        renderer.render(np.full((3, 3), np.nan), np.array([[0, 1, 2]]), cams, 8)


def test_missing_egl_names_packages(monkeypatch):
    import moderngl

    def boom(*a, **k):
        raise Exception("libEGL.so not loaded")

    monkeypatch.setattr(moderngl, "create_standalone_context", boom)
    with pytest.raises(RendererUnavailableError, match="libegl1.*libgl1-mesa-dri"):
        Renderer()


def test_project_matches_render_center(renderer):
    cams = fit_rig(np.array([[-1.0, -1, -1], [1, 1, 1]]), 4, (10.0,), orthographic_proj=False)
    pix, depth, _ = project(cams, cams.center[None], 32, 32)
    assert np.allclose(pix[:, 0], 16.0) and (depth > 0).all()


def test_tight_framing_keeps_mesh_inside_and_larger(renderer):
    m = trimesh.creation.box((0.3, 1.8, 0.2))
    loose = fit_rig(m.vertices, 4, (0.0, 30.0))
    tight = fit_rig(m.vertices, 4, (0.0, 30.0), tight=True, margin=1.02)
    gl = renderer.render(m.vertices, m.faces, loose, 64)
    gt = renderer.render(m.vertices, m.faces, tight, 64)
    assert gt.mask.sum() > 1.15 * gl.mask.sum()
    # nothing touches the border: the whole mesh is in view
    assert not gt.mask[:, [0, -1], :].any() and not gt.mask[:, :, [0, -1]].any()
