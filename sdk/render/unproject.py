"""Per-pixel features -> per-vertex features.

Every vertex is projected into every view; it is *visible* in a view when the pixel it lands
on shows one of its own faces (triangle-id test) or a surface at its depth (depth test, for
vertices whose faces are smaller than a pixel). Visible samples are weighted by the cosine
between the surface normal and the viewing ray (grazing views are unreliable) and averaged
across views. Vertices no view sees get features by harmonic diffusion over the mesh graph
(seen vertices as boundary values); components nobody sees copy their nearest seen vertex.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from ..errors import InvalidMeshError, OptionsError
from .cameras import Cameras, project
from .multiview import GeometryRender


@dataclass
class ViewSamples:
    """Visible (vertex, view) pairs; M samples.

    vertex (M,) i64, view (M,) i64, row (M,) i64, col (M,) i64 pixel indices,
    weight (M,) f64 in (0, 1]: cosine of the viewing angle at that pixel.
    """

    vertex: np.ndarray
    view: np.ndarray
    row: np.ndarray
    col: np.ndarray
    weight: np.ndarray

    def gather(self, pixel_features: np.ndarray) -> np.ndarray:
        """(M,C) features of the sampled pixels from (n,H,W,C) (or (n,H,W) -> (M,))."""
        return pixel_features[self.view, self.row, self.col]

    def weighted_mean(self, feats: np.ndarray, n_vertices: int):
        """Per-vertex weighted mean of per-sample features (M,C): ((V,C), weight sum (V,))."""
        w = sp.csr_matrix((self.weight, (self.vertex, np.arange(len(self.vertex)))),
                          shape=(n_vertices, len(self.vertex)))
        wsum = np.asarray(w.sum(1)).ravel()
        acc = np.asarray(w @ feats)
        acc[wsum > 0] /= wsum[wsum > 0, None]
        return acc, wsum


@dataclass
class VertexFeatures:
    """features (V,C) f64; weight (V,) summed view weights (0 where unseen);
    seen (V,) bool; n_views (V,) i64 number of views that saw the vertex."""

    features: np.ndarray
    weight: np.ndarray
    seen: np.ndarray
    n_views: np.ndarray


def sample_vertices(render: GeometryRender, cams: Cameras, vertices: np.ndarray, faces: np.ndarray,
                    *, min_cos: float = 0.05, depth_tol_px: float = 2.0) -> ViewSamples:
    """Visible vertex/view samples. vertices (V,3) metres; faces (F,3) the rendered faces."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n, h, w = render.tri_id.shape
    if len(cams) != n:
        raise OptionsError(f"unprojection: {len(cams)} cameras but {n} rendered views")
    pix, depth, cam = project(cams, v, h, w)
    col = np.floor(pix[..., 0]).astype(np.int64)
    row = np.floor(pix[..., 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h) & (depth > 0)
    view_idx, vert_idx = np.nonzero(inside)
    r, c = row[view_idx, vert_idx], col[view_idx, vert_idx]
    tri = render.tri_id[view_idx, r, c]
    fg = tri >= 0
    view_idx, vert_idx, r, c, tri = view_idx[fg], vert_idx[fg], r[fg], c[fg], tri[fg]
    incident = (f[tri] == vert_idx[:, None]).any(axis=1)
    # world size of one pixel at the vertex: fixed for orthographic, grows with depth otherwise
    if cams.orthographic:
        px = 2.0 / (cams.proj[view_idx, 1, 1] * h)
    else:
        px = 2.0 * depth[view_idx, vert_idx] / (cams.proj[view_idx, 1, 1] * h)
    dz = np.abs(render.depth[view_idx, r, c] - depth[view_idx, vert_idx])
    visible = incident | (dz <= depth_tol_px * px)
    nrm = render.normals[view_idx, r, c].astype(np.float64)
    if cams.orthographic:
        cos = nrm[:, 2]
    else:
        ray = -cam[view_idx, vert_idx]
        cos = np.einsum("mi,mi->m", nrm, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    keep = visible & (cos >= min_cos)
    return ViewSamples(vert_idx[keep], view_idx[keep], r[keep], c[keep], np.clip(cos[keep], 0.0, 1.0))


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """(E,2) unique undirected edges (i < j) of a triangle mesh."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def diffuse_features(features: np.ndarray, known: np.ndarray, vertices: np.ndarray,
                     faces: np.ndarray) -> np.ndarray:
    """Fill unknown rows of features (V,C) by harmonic interpolation over the mesh graph.

    known (V,) bool. Uniform edge weights (robust on non-manifold and degenerate meshes).
    Connected components without any known vertex copy the Euclidean-nearest known vertex.
    """
    x = np.array(features, np.float64, copy=True)
    squeeze = x.ndim == 1
    if squeeze:
        x = x[:, None]
    nv = len(x)
    known = np.asarray(known, bool)
    if known.all():
        return x[:, 0] if squeeze else x
    if not known.any():
        raise InvalidMeshError("unprojection: no vertex is visible in any view")
    e = mesh_edges(faces)
    a = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(nv, nv)).tocsr()
    ncomp, comp = sp.csgraph.connected_components(a, directed=False)
    has_known = np.zeros(ncomp, bool)
    has_known[comp[known]] = True
    solvable = ~known & has_known[comp]
    if solvable.any():
        u = np.nonzero(solvable)[0]
        s = np.nonzero(known)[0]
        deg = np.asarray(a.sum(axis=1)).ravel()
        l_uu = sp.diags(deg[u]) - a[u][:, u]
        rhs = a[u][:, s] @ x[s]
        x[u] = spla.spsolve(l_uu.tocsc(), rhs).reshape(len(u), -1)
    orphan = ~known & ~has_known[comp]
    if orphan.any():
        _, nn = cKDTree(np.asarray(vertices)[known]).query(np.asarray(vertices)[orphan])
        x[orphan] = x[known][nn]
    return x[:, 0] if squeeze else x


def unproject_features(pixel_features: np.ndarray, samples: ViewSamples, vertices: np.ndarray,
                       faces: np.ndarray, *, diffuse: bool = True) -> VertexFeatures:
    """View-angle-weighted average of per-pixel features (n,H,W,C) over each vertex's samples."""
    pf = np.asarray(pixel_features)
    if pf.ndim == 3:
        pf = pf[..., None]
    nv = len(vertices)
    acc, wsum = samples.weighted_mean(samples.gather(pf).astype(np.float64), nv)
    seen = wsum > 0
    if diffuse:
        acc = diffuse_features(acc, seen, vertices, faces)
    n_views = np.bincount(samples.vertex, minlength=nv)
    return VertexFeatures(acc, wsum, seen, n_views)
