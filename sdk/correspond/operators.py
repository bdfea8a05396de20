"""Spectral and gradient operators for DiffusionNet-style networks on arbitrary garment meshes.

Garments arrive as whatever an artist or a pattern tool exported: several pieces, duplicated
seam vertices, T-junctions, edges shared by three faces, unreferenced vertices.  Everything
here is built so that such input yields finite, usable operators:

* the Laplacian and lumped mass come from the tufted intrinsic cover
  (``robust_laplacian.mesh_laplacian``), which is positive semi-definite for any triangle soup;
* coincident vertices (distance <= ``weld_tol``) are merged before anything is computed, so a
  panel seam written as two rows of duplicate vertices still lets heat and gradients cross it;
  the results are copied back to every duplicate;
* unreferenced vertices get zero mass, zero eigenvector rows and zero gradient weights
  (they carry their own input features only);
* the eigenproblem is solved by shift-invert Lanczos and retried with a growing shift when the
  factorisation or the iteration fails; tiny meshes use a dense solver.

The spatial gradient is not a sparse matrix (sparse tensors do not export to ONNX) but a fixed
number ``K`` of neighbour indices and weights per vertex, expressed in a per-vertex tangent
frame ``(e1, e2)``::

    grad_e1 f[i] = sum_j wx[i, j] * (f[idx[i, j]] - f[i])
    grad_e2 f[i] = sum_j wy[i, j] * (f[idx[i, j]] - f[i])

so a network computes gradient features with one gather and two weighted sums.  Padding slots
point at the vertex itself with weight 0.

Operators are unit-agnostic (eigenvalues scale with 1/length^2); callers decide the units of the
positions they pass in.  Results can be cached on disk keyed by a hash of the mesh and options.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, asdict

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import InvalidMeshError, SpectralError
from ..mesh import check_arrays, face_normals

OPERATORS_VERSION = 1


@dataclass(frozen=True)
class OperatorOptions:
    """How operators are built.

    k_eig: number of Laplacian eigenpairs (the network's spectral width; fixed per model).
    n_neighbors: K, neighbour slots of the gradient operator.
    weld_tol: vertices closer than this (in the units of the positions) are merged first.
    eig_shift: initial diagonal shift ``eps * M`` that makes ``L + eps M`` positive definite.
    eig_retries: how many times the shift is multiplied by 10 after a failed solve.
    """

    k_eig: int = 128
    n_neighbors: int = 8
    weld_tol: float = 1e-6
    eig_shift: float = 1e-8
    eig_retries: int = 4


@dataclass
class SpectralOperators:
    """Operators of one mesh with N vertices (all rows follow the input vertex order).

    mass     (N,)    lumped (Voronoi-like) vertex areas, length^2; 0 for unreferenced vertices.
    evals    (k,)    Laplacian eigenvalues, ascending, 1/length^2 (padded with 0 if N < k).
    evecs    (N,k)   M-orthonormal eigenvectors (padding columns are 0).
    normals  (N,3)   unit vertex normals (area weighted; each piece oriented by a majority vote).
    frames   (N,2,3) tangent basis e1, e2 per vertex (orthonormal, orthogonal to the normal).
    grad_idx (N,K)   int64 neighbour indices (self for padding slots).
    grad_wx  (N,K)   weights of the e1 derivative.
    grad_wy  (N,K)   weights of the e2 derivative.
    n_components     number of connected pieces after welding.
    key              hash of the inputs (vertices, faces, options) used for caching.
    """

    mass: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray
    normals: np.ndarray
    frames: np.ndarray
    grad_idx: np.ndarray
    grad_wx: np.ndarray
    grad_wy: np.ndarray
    n_components: int
    key: str

    @property
    def n_vertices(self) -> int:
        return int(self.mass.shape[0])

    def gradient(self, f: np.ndarray) -> np.ndarray:
        """Tangent gradient of per-vertex values f (N,) or (N,C) -> (N,2) or (N,2,C)."""
        f = np.asarray(f, dtype=np.float64)
        diff = f[self.grad_idx] - f[:, None]
        if f.ndim == 1:
            return np.stack([(self.grad_wx * diff).sum(1), (self.grad_wy * diff).sum(1)], axis=1)
        return np.stack(
            [np.einsum("nk,nkc->nc", self.grad_wx, diff), np.einsum("nk,nkc->nc", self.grad_wy, diff)],
            axis=1,
        )

    def to_npz_dict(self) -> dict:
        return {
            "mass": self.mass, "evals": self.evals, "evecs": self.evecs, "normals": self.normals,
            "frames": self.frames, "grad_idx": self.grad_idx, "grad_wx": self.grad_wx,
            "grad_wy": self.grad_wy, "n_components": np.int64(self.n_components),
            "key": np.array(self.key), "version": np.int64(OPERATORS_VERSION),
        }

    @classmethod
    def from_npz_dict(cls, d) -> "SpectralOperators":
        return cls(
            mass=d["mass"], evals=d["evals"], evecs=d["evecs"], normals=d["normals"],
            frames=d["frames"], grad_idx=d["grad_idx"], grad_wx=d["grad_wx"], grad_wy=d["grad_wy"],
            n_components=int(d["n_components"]), key=str(d["key"]),
        )


# --------------------------------------------------------------------------------------------
# validation and welding


def _validate(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    return check_arrays(vertices, faces, "operators")


def weld_vertices(v: np.ndarray, tol: float) -> np.ndarray:
    """Representative index per vertex: vertices within ``tol`` of each other share one.

    Quantises to a grid of cell ``tol`` and also checks the neighbouring cells through a KD-tree
    so that two points straddling a cell border still merge.  Returns rep (N,) int64 with
    rep[rep] == rep (the smallest index of each cluster).
    """
    n = v.shape[0]
    if tol <= 0 or n < 2:
        return np.arange(n, dtype=np.int64)
    from scipy.spatial import cKDTree

    pairs = cKDTree(v).query_pairs(r=tol, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n, dtype=np.int64)
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = sp.csgraph.connected_components(g, directed=False)
    # smallest original index of each cluster is its representative
    first = np.full(lab.max() + 1, n, dtype=np.int64)
    np.minimum.at(first, lab, np.arange(n, dtype=np.int64))
    return first[lab]


# --------------------------------------------------------------------------------------------
# normals and frames


def vertex_normals(v: np.ndarray, f: np.ndarray, orient_pieces: bool = True) -> np.ndarray:
    """Area-weighted unit vertex normals (N,3).

    With ``orient_pieces`` each face-connected piece is flipped as a whole when most of its area
    faces the piece's own centroid axis (a vertical line through the centroid): garments are
    worn around a body, so "outward" is away from it.  This fixes pieces exported with
    reversed winding without touching consistently wound ones.  Vertices without faces get
    (0,1,0).
    """
    n = v.shape[0]
    fn = face_normals(v, f)  # (F,3), |fn| = 2*area
    if orient_pieces and len(f):
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        ncomp, lab = sp.csgraph.connected_components(g, directed=False)
        flab = lab[f[:, 0]]
        cen = v[f].mean(1)  # face centroids
        area = np.linalg.norm(fn, axis=1)
        w = np.bincount(flab, weights=area, minlength=ncomp) + 1e-30
        cx = np.bincount(flab, weights=area * cen[:, 0], minlength=ncomp) / w
        cz = np.bincount(flab, weights=area * cen[:, 2], minlength=ncomp) / w
        radial = cen - np.stack([cx[flab], cen[:, 1], cz[flab]], 1)
        vote = np.bincount(flab, weights=(fn * radial).sum(1), minlength=ncomp)
        fn = fn * np.where(vote[flab] < 0, -1.0, 1.0)[:, None]
    vn = np.zeros((n, 3))
    for c in range(3):
        np.add.at(vn, f[:, c], fn)
    norm = np.linalg.norm(vn, axis=1)
    bad = norm < 1e-20
    vn[bad] = (0.0, 1.0, 0.0)
    norm[bad] = 1.0
    return vn / norm[:, None]


def tangent_frames(normals: np.ndarray) -> np.ndarray:
    """Orthonormal tangent basis (N,2,3) per vertex; e1 = world x (or z) projected to the plane."""
    ref = np.zeros_like(normals)
    use_z = np.abs(normals[:, 0]) > 0.9
    ref[~use_z, 0] = 1.0
    ref[use_z, 2] = 1.0
    e1 = ref - (ref * normals).sum(1, keepdims=True) * normals
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normals, e1)
    return np.stack([e1, e2], axis=1)


# --------------------------------------------------------------------------------------------
# gradient operator


def gradient_stencil(v: np.ndarray, f: np.ndarray, normals: np.ndarray, frames: np.ndarray,
                     k: int, reg: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares tangent gradient over the (up to) k nearest edge neighbours.

    For vertex i with neighbour offsets d_j = p_j - p_i projected to the tangent plane,
    2D coordinates E (k,2): g = (E^T E + lam I)^-1 E^T (f_j - f_i), with lam = reg * mean|d|^2
    (keeps boundary vertices whose neighbours are nearly collinear finite).
    Returns idx (N,k) int64, wx (N,k), wy (N,k).
    """
    n = v.shape[0]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    e = np.concatenate([e, e[:, ::-1]])
    e = np.unique(e, axis=0)  # directed, both ways, sorted by source
    src, dst = e[:, 0], e[:, 1]
    dist = np.linalg.norm(v[dst] - v[src], axis=1)
    order = np.lexsort((dist, src))
    src, dst, dist = src[order], dst[order], dist[order]
    start = np.searchsorted(src, np.arange(n))
    rank = np.arange(len(src)) - start[src]
    keep = rank < k
    idx = np.repeat(np.arange(n, dtype=np.int64)[:, None], k, axis=1)
    valid = np.zeros((n, k), dtype=bool)
    idx[src[keep], rank[keep]] = dst[keep]
    valid[src[keep], rank[keep]] = True

    d = v[idx] - v[:, None, :]  # (N,k,3)
    E = np.einsum("nkc,ntc->nkt", d, frames)  # (N,k,2) tangent coordinates
    E = E * valid[..., None]
    A = np.einsum("nki,nkj->nij", E, E)  # (N,2,2)
    lam = reg * (np.einsum("nki,nki->n", E, E) / np.maximum(valid.sum(1), 1)) + 1e-30
    A[:, 0, 0] += lam
    A[:, 1, 1] += lam
    # closed-form 2x2 inverse (vectorised, no per-vertex solve)
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    inv = np.stack([np.stack([A[:, 1, 1], -A[:, 0, 1]], -1),
                    np.stack([-A[:, 1, 0], A[:, 0, 0]], -1)], 1) / det[:, None, None]
    W = np.einsum("nij,nkj->nik", inv, E)  # (N,2,k)
    W = W * valid[:, None, :]
    isolated = valid.sum(1) == 0
    W[isolated] = 0.0
    return idx, W[:, 0, :].copy(), W[:, 1, :].copy()


# --------------------------------------------------------------------------------------------
# Laplacian eigenbasis


def _eigs(L: sp.spmatrix, M: sp.spmatrix, k: int, shift: float, retries: int) -> tuple[np.ndarray, np.ndarray]:
    n = L.shape[0]
    if n <= max(2 * k + 1, 600):
        # small meshes: dense generalized eigenproblem is cheap and never fails
        Ld = L.toarray()
        Md = M.toarray()
        w, U = scipy.linalg.eigh(Ld + shift * Md, Md, subset_by_index=[0, min(k, n) - 1])
        return np.maximum(w - shift, 0.0), U
    eps = shift
    last = None
    # ARPACK's default start vector comes from its own generator, whose state differs between
    # calls and processes: the eigenbasis (and every correspondence downstream) then changes by
    # ~1e-5 between runs. A seeded start vector makes the result a function of the mesh alone.
    v0 = np.random.default_rng(0).standard_normal(n)
    for _ in range(retries + 1):
        try:
            A = (L + eps * M).tocsc()
            w, U = sla.eigsh(A, k=k, M=M, sigma=0.0, which="LM", tol=1e-8, v0=v0)
            if np.all(np.isfinite(w)) and np.all(np.isfinite(U)):
                order = np.argsort(w)
                return np.maximum(w[order] - eps, 0.0), U[:, order]
            last = "non-finite eigenpairs"
        except (RuntimeError, sla.ArpackError, sla.ArpackNoConvergence) as ex:  # pragma: no cover
            last = repr(ex)
        eps *= 10.0
    raise SpectralError(f"Laplacian eigen-decomposition failed after {retries + 1} tries "
                        f"(N={n}, k={k}, last shift {eps / 10:g}): {last}")


def compute_operators(vertices, faces, options: OperatorOptions | None = None,
                      cache_dir: str | os.PathLike | None = None) -> SpectralOperators:
    """Build DiffusionNet operators for a (possibly non-manifold, multi-piece) triangle mesh.

    vertices (N,3) float (any unit; operators scale with it), faces (F,3) int.
    Degenerate faces (repeated index after welding) are ignored.  With ``cache_dir`` the result
    is stored as ``<cache_dir>/<key>.npz`` and re-read next time.
    Raises InvalidMeshError on malformed input and SpectralError if no eigenbasis can be found.
    """
    opt = options or OperatorOptions()
    v, f = _validate(vertices, faces)
    key = operators_key(v, f, opt)
    if cache_dir is not None:
        path = os.path.join(os.fspath(cache_dir), f"{key}.npz")
        if os.path.exists(path):
            try:
                with np.load(path) as d:
                    if int(d["version"]) == OPERATORS_VERSION and d["mass"].shape[0] == v.shape[0]:
                        return SpectralOperators.from_npz_dict(d)
            except Exception:  # a broken cache file is rebuilt, never trusted
                pass
    ops = _compute(v, f, opt, key)
    if cache_dir is not None:
        os.makedirs(cache_dir, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=os.fspath(cache_dir), suffix=".npz.tmp")
        os.close(fd)
        with open(tmp, "wb") as fh:
            np.savez(fh, **ops.to_npz_dict())
        os.replace(tmp, path)
    return ops


def operators_key(v: np.ndarray, f: np.ndarray, opt: OperatorOptions) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(v, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(f, dtype=np.int64).tobytes())
    h.update(repr((OPERATORS_VERSION, sorted(asdict(opt).items()))).encode())
    return h.hexdigest()[:24]


def welded_mesh(vertices, faces, weld_tol: float = OperatorOptions.weld_tol):
    """The mesh operators are built on: coincident vertices merged, degenerate faces and
    unreferenced vertices dropped.  Returns (vc (m,3), fc (G,3), rep (N,), remap (N,)) where
    rep is the weld representative of each input vertex and remap[rep[i]] its compact index
    (-1 for unreferenced vertices)."""
    v, f = _validate(vertices, faces)
    n = v.shape[0]
    rep = weld_vertices(v, weld_tol)
    fw = rep[f]
    fw = fw[(fw[:, 0] != fw[:, 1]) & (fw[:, 1] != fw[:, 2]) & (fw[:, 2] != fw[:, 0])]
    if len(fw) == 0:
        raise InvalidMeshError("operators: every face is degenerate (repeated vertex indices after welding)")
    used = np.unique(fw)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[fw], rep, remap


def laplacian(vertices, faces, weld_tol: float = OperatorOptions.weld_tol):
    """Tufted-cover cotan Laplacian L (m,m) (weak form, PSD) and lumped mass M (m,m) of the
    welded mesh (see :func:`welded_mesh`)."""
    vc, fc, _, _ = welded_mesh(vertices, faces, weld_tol)
    return _laplacian(vc, fc)


def _compute(v: np.ndarray, f: np.ndarray, opt: OperatorOptions, key: str) -> SpectralOperators:
    n = v.shape[0]
    k = int(opt.k_eig)
    vc, fc, rep, remap = welded_mesh(v, f, opt.weld_tol)
    m = len(vc)

    L, M = _laplacian(vc, fc)
    mc = np.asarray(M.diagonal()).astype(np.float64)
    kk = min(k, m)
    evals_c, evecs_c = _eigs(L, M, kk, opt.eig_shift, opt.eig_retries)

    ncomp, _ = sp.csgraph.connected_components(
        sp.coo_matrix((np.ones(len(fc) * 3), (fc.ravel(), np.roll(fc, 1, axis=1).ravel())), shape=(m, m)),
        directed=False)

    normals_c = vertex_normals(vc, fc)
    frames_c = tangent_frames(normals_c)
    gidx_c, gwx_c, gwy_c = gradient_stencil(vc, fc, normals_c, frames_c, opt.n_neighbors)

    # expand back to the input vertex order: compact index per input vertex (or -1)
    cidx = remap[rep]
    ok = cidx >= 0
    ci = np.where(ok, cidx, 0)
    mult = np.bincount(cidx[ok], minlength=m).astype(np.float64)  # duplicates per welded vertex
    mass = np.where(ok, mc[ci] / np.maximum(mult[ci], 1.0), 0.0)
    evecs = np.zeros((n, k))
    evecs[:, :kk] = np.where(ok[:, None], evecs_c[ci], 0.0)
    evals = np.zeros(k)
    evals[:kk] = evals_c
    normals = np.where(ok[:, None], normals_c[ci], np.array([0.0, 1.0, 0.0]))
    frames = tangent_frames(normals)
    # neighbour indices refer to compact vertices; point them at one input vertex each
    back = np.full(m, n, dtype=np.int64)
    np.minimum.at(back, cidx[ok], np.nonzero(ok)[0])  # first input vertex of each compact vertex
    gidx = np.where(ok[:, None], back[gidx_c[ci]], np.arange(n)[:, None])
    gwx = np.where(ok[:, None], gwx_c[ci], 0.0)
    gwy = np.where(ok[:, None], gwy_c[ci], 0.0)
    return SpectralOperators(mass=mass, evals=evals, evecs=evecs, normals=normals, frames=frames,
                             grad_idx=gidx.astype(np.int64), grad_wx=gwx, grad_wy=gwy,
                             n_components=int(ncomp), key=key)


def _laplacian(v: np.ndarray, f: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    import robust_laplacian

    L, M = robust_laplacian.mesh_laplacian(np.ascontiguousarray(v, dtype=np.float64),
                                           np.ascontiguousarray(f, dtype=np.int64))
    L = sp.csr_matrix(L)
    M = sp.csr_matrix(M)
    d = M.diagonal()
    if not np.all(np.isfinite(L.data)) or not np.all(np.isfinite(d)):
        raise SpectralError("robust Laplacian produced non-finite entries (degenerate geometry?)")
    # zero-area clusters (e.g. fully collapsed slivers) would make M singular
    floor = max(float(d[d > 0].mean()) * 1e-8 if np.any(d > 0) else 1e-12, 1e-300)
    if np.any(d <= floor):
        M = sp.diags(np.maximum(d, floor)).tocsr()
    return L, M
