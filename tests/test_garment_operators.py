"""Operators of sdk.correspond.operators on a deliberately broken garment-like mesh."""

import numpy as np
import pytest

from sdk.correspond.operators import OperatorOptions, compute_operators, laplacian
from sdk.errors import InvalidMeshError


def grid_panel(nx, ny, origin, ex, ey):
    """Planar (nx*ny) vertex grid spanned by ex, ey; returns vertices, faces."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    v = origin + i.reshape(-1, 1) / (nx - 1) * ex + j.reshape(-1, 1) / (ny - 1) * ey
    idx = (i * ny + j)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v.astype(float), f


def broken_mesh():
    """Several pieces and every defect the operators must survive.

    A: planar panel z=0 on [0,1]x[0,1]; B and C: two fins sharing A's edge x=0.5 (three faces
    on those edges); D: a panel continuing A beyond y=1 written with its own duplicate seam
    vertices; E: a separate curved piece; a T-junction on D; an unreferenced vertex; a
    degenerate face.  Returns vertices, faces and index ranges.
    """
    va, fa = grid_panel(11, 11, np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    parts_v, parts_f, off = [va], [fa], len(va)
    ranges = {"A": (0, len(va))}
    spine = np.nonzero(np.isclose(va[:, 0], 0.5))[0]  # A's vertices on the line x=0.5
    spine = spine[np.argsort(va[spine, 1])]
    for name, tilt in (("B", np.array([0.0, 0.0, 0.4])), ("C", np.array([0.2, 0.0, -0.4]))):
        out = va[spine] + tilt
        vb = out
        fb = []
        idx_out = off + np.arange(len(out))
        for k in range(len(spine) - 1):
            fb.append([spine[k], spine[k + 1], idx_out[k + 1]])
            fb.append([spine[k], idx_out[k + 1], idx_out[k]])
        parts_v.append(vb)
        parts_f.append(np.array(fb))
        ranges[name] = (off, off + len(vb))
        off += len(vb)
    vd, fd = grid_panel(11, 6, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0.5, 0]))
    # T-junction: split one face of D at an edge midpoint without splitting its neighbour
    a, b, c = fd[7]
    mid = len(vd)
    vd = np.vstack([vd, 0.5 * (vd[a] + vd[b])])
    fd = np.vstack([np.delete(fd, 7, axis=0), [[a, mid, c], [mid, b, c]]])
    parts_v.append(vd)
    parts_f.append(fd + off)
    ranges["D"] = (off, off + len(vd))
    off += len(vd)
    th, ph = np.meshgrid(np.linspace(0.2, 1.2, 9), np.linspace(0, 2.5, 12), indexing="ij")
    ve = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1).reshape(-1, 3) * 0.3
    ve = ve + np.array([3.0, 0.0, 0.0])
    i, j = np.meshgrid(np.arange(8), np.arange(11), indexing="ij")
    q = i * 12 + j
    fe = np.concatenate([np.stack([q, q + 12, q + 13], -1).reshape(-1, 3), np.stack([q, q + 13, q + 1], -1).reshape(-1, 3)])
    parts_v.append(ve)
    parts_f.append(fe + off)
    ranges["E"] = (off, off + len(ve))
    off += len(ve)
    parts_v.append(np.array([[9.0, 9.0, 9.0]]))  # unreferenced vertex
    ranges["iso"] = (off, off + 1)
    off += 1
    V = np.vstack(parts_v)
    F = np.vstack(parts_f + [np.array([[0, 0, 1]])])  # + a degenerate face
    return V, F.astype(np.int64), ranges


@pytest.fixture(scope="module")
def mesh():
    return broken_mesh()


@pytest.fixture(scope="module")
def ops(mesh):
    V, F, _ = mesh
    return compute_operators(V, F, OperatorOptions(k_eig=32))


def test_mesh_is_really_broken(mesh):
    V, F, _ = mesh
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), 1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert (cnt >= 3).sum() >= 10  # fin edges shared by three faces


def test_laplacian_psd_and_finite(mesh):
    V, F, _ = mesh
    L, M = laplacian(V, F)
    Ld = L.toarray()
    assert np.all(np.isfinite(Ld)) and np.all(np.isfinite(M.diagonal()))
    assert np.allclose(Ld, Ld.T, atol=1e-12)
    w = np.linalg.eigvalsh(Ld)
    assert w.min() > -1e-9 * max(1.0, w.max())
    assert np.all(M.diagonal() > 0)


def test_operators_finite_and_orthonormal(ops, mesh):
    V, F, r = mesh
    for a in (ops.mass, ops.evals, ops.evecs, ops.normals, ops.frames, ops.grad_wx, ops.grad_wy):
        assert np.all(np.isfinite(a))
    assert np.all(ops.evals >= 0) and np.all(np.diff(ops.evals) >= -1e-9)
    # pieces after welding: A+B+C+D (D's seam welds onto A), E -> 2; so two zero eigenvalues
    assert ops.n_components == 2
    assert ops.evals[1] < 1e-6 and ops.evals[2] > 1e-3
    G = ops.evecs.T @ (ops.mass[:, None] * ops.evecs)
    assert np.abs(G - np.eye(G.shape[0])).max() < 1e-6
    lo, hi = r["iso"]
    assert ops.mass[lo] == 0 and np.all(ops.evecs[lo] == 0) and np.all(ops.grad_wx[lo] == 0)
    assert ops.grad_idx.shape == (len(V), 8) and ops.grad_idx.min() >= 0 and ops.grad_idx.max() < len(V)


def test_duplicate_seam_vertices_share_values(ops, mesh):
    V, F, r = mesh
    lo, hi = r["D"]
    seam_d = np.arange(lo, hi)[np.isclose(V[lo:hi, 1], 1.0)]
    seam_a = np.array([np.nonzero(np.all(np.isclose(V[: r["A"][1]], V[i]), 1))[0][0] for i in seam_d])
    assert len(seam_d) == 11
    assert np.allclose(ops.evecs[seam_d], ops.evecs[seam_a])
    # the duplicate pair together carries the welded vertex's mass once
    assert np.allclose(ops.mass[seam_d], ops.mass[seam_a])


def test_gradient_of_linear_function(ops, mesh):
    V, F, r = mesh
    a = np.array([0.7, -1.3, 0.4])
    g = ops.gradient(V @ a)
    true = np.einsum("ntc,c->nt", ops.frames, a)
    # interior of the flat panel A away from the fins and borders: exact up to regularisation
    lo, hi = r["A"]
    x, y = V[lo:hi, 0], V[lo:hi, 1]
    inner = np.arange(lo, hi)[(x > 0.15) & (x < 0.35) & (y > 0.15) & (y < 0.85)]
    err = np.linalg.norm(g[inner] - true[inner], axis=1) / np.linalg.norm(true[inner], axis=1)
    assert err.max() < 5e-3
    # curved piece E: gradient of a linear function recovered to first order
    lo, hi = r["E"]
    e = np.linalg.norm(g[lo:hi] - true[lo:hi], axis=1) / np.linalg.norm(a)
    assert np.median(e) < 0.1
    # everywhere (fins, non-manifold spine, T-junction): finite and bounded
    ok = np.linalg.norm(true, axis=1) > 1e-6
    assert np.all(np.isfinite(g)) and np.median(np.linalg.norm(g[ok] - true[ok], axis=1)) < 0.3


def test_cache_roundtrip(tmp_path, mesh):
    V, F, _ = mesh
    opt = OperatorOptions(k_eig=16)
    a = compute_operators(V, F, opt, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    b = compute_operators(V, F, opt, cache_dir=tmp_path)
    assert b.key == a.key and np.array_equal(a.evecs, b.evecs) and np.array_equal(a.grad_idx, b.grad_idx)
    V2 = V.copy()
    V2[0, 0] += 1e-3
    c = compute_operators(V2, F, opt, cache_dir=tmp_path)
    assert c.key != a.key and len(list(tmp_path.glob("*.npz"))) == 2


def test_typed_errors(mesh):
    V, F, _ = mesh
    Vb = V.copy()
    Vb[3] = np.nan
    with pytest.raises(InvalidMeshError, match="NaN"):
        compute_operators(Vb, F)
    with pytest.raises(InvalidMeshError, match="out of range"):
        compute_operators(V, np.vstack([F, [[0, 1, len(V)]]]))
    with pytest.raises(InvalidMeshError, match="degenerate"):
        compute_operators(V, np.array([[0, 0, 1], [2, 2, 2]]))
