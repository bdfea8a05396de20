"""NumPy SMPL+D body model: shape blendshapes, joints, linear blend skinning, displacement and
per-axis scale, with a hand-written reverse-mode gradient (``vjp``).

Conventions (see docs/contracts.md): metres, y-up, facing +z, +x is the character's left.
Pose is axis-angle per joint, (J,3) radians, each joint's rotation expressed in the world-aligned
frame of its rest pose (SMPL convention); the identity pose is the rest pose (an A-pose for the
default body). All computation is float64.

    v_shaped = v_template + shapedirs @ betas + displacement              (V,3)
    J_rest   = J_template + J_shapedirs @ betas                           (J,3)
    G_j      = G_parent(j) @ [R(pose_j) | J_rest_j - J_rest_parent(j)]    world joint frames
    v_posed  = sum_j w_ij (Rg_j (v_shaped_i - J_rest_j) + t_j)            (LBS)
    vertices = scale * v_posed + transl;  joints = scale * t + transl

(optional ``posedirs``, as in SMPL files, add ``posedirs @ (R_j - I)`` for j >= 1 to v_shaped
before skinning.)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelFileError, OptionsError

# Basis of skew matrices: _SKEW[i] = [e_i]_x, so [r]_x = einsum('i,iab->ab', r, _SKEW).
_SKEW = np.zeros((3, 3, 3))
_SKEW[0, 2, 1], _SKEW[0, 1, 2] = 1.0, -1.0
_SKEW[1, 0, 2], _SKEW[1, 2, 0] = 1.0, -1.0
_SKEW[2, 1, 0], _SKEW[2, 0, 1] = 1.0, -1.0

# Below this angle the Rodrigues coefficients use their Taylor series (exact to ~1e-16 there).
_SMALL_ANGLE = 1e-3


def _rodrigues_coeffs(pose: np.ndarray):
    """Coefficients of R = I + a K + b K^2 (K = [r]_x, unnormalised) and of their radial
    derivatives c = a'/theta, d = b'/theta, for (J,3) axis-angles. Returns four (J,) arrays."""
    th2 = np.einsum("ji,ji->j", pose, pose)
    th = np.sqrt(th2)
    small = th < _SMALL_ANGLE
    ts = np.where(small, 1.0, th)        # avoid 0/0 in the branch np.where discards
    s, co = np.sin(ts), np.cos(ts)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, s / ts)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - co) / ts**2)
    c = np.where(small, -1.0 / 3.0 + th2 / 30.0, (ts * co - s) / ts**3)
    d = np.where(small, -1.0 / 12.0 + th2 / 180.0, (ts * s - 2.0 * (1.0 - co)) / ts**4)
    return a, b, c, d


def rodrigues(pose: np.ndarray) -> np.ndarray:
    """Axis-angle (J,3) -> rotation matrices (J,3,3)."""
    pose = np.asarray(pose, dtype=np.float64)
    a, b, _, _ = _rodrigues_coeffs(pose)
    K = np.einsum("ji,iab->jab", pose, _SKEW)
    K2 = K @ K
    return np.eye(3)[None] + a[:, None, None] * K + b[:, None, None] * K2


def rodrigues_vjp(pose: np.ndarray, dR: np.ndarray) -> np.ndarray:
    """Gradient w.r.t. the axis-angles (J,3) of a scalar whose gradient w.r.t. R(pose) is dR (J,3,3).

    dR/dr_i = a E_i + b (E_i K + K E_i) + c r_i K + d r_i K^2 with E_i = [e_i]_x.
    """
    a, b, c, d = _rodrigues_coeffs(pose)
    K = np.einsum("ji,iab->jab", pose, _SKEW)
    K2 = K @ K
    g_E = np.einsum("jab,iab->ji", dR, _SKEW)                       # <dR, E_i>
    # <dR, E_i K + K E_i> = <dR K^T + K^T dR, E_i>
    Kt = np.transpose(K, (0, 2, 1))
    g_EK = np.einsum("jab,iab->ji", dR @ Kt + Kt @ dR, _SKEW)
    g_K = np.einsum("jab,jab->j", dR, K)
    g_K2 = np.einsum("jab,jab->j", dR, K2)
    return (a[:, None] * g_E + b[:, None] * g_EK
            + (c * g_K + d * g_K2)[:, None] * pose)


@dataclass
class BodyParams:
    """Parameters of one body. pose (J,3) axis-angle rad; betas (B,); transl (3,) m;
    displacement (V,3) m or None; scale (3,) per world axis or None (= ones)."""
    pose: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    displacement: np.ndarray | None = None
    scale: np.ndarray | None = None


@dataclass
class BodyOutput:
    """vertices (V,3) m; joints (J,3) m; transforms (J,4,4): transforms[j] @ [v_rest, 1] gives
    the final position of a rest-shaped point rigidly attached to joint j (scale and transl
    included)."""
    vertices: np.ndarray
    joints: np.ndarray
    transforms: np.ndarray
    _cache: dict | None = field(default=None, repr=False, compare=False)


def _as_params(params) -> BodyParams:
    if isinstance(params, BodyParams):
        return params
    if isinstance(params, dict):
        return BodyParams(pose=params.get("pose"), betas=params.get("betas"),
                          transl=params.get("transl"), displacement=params.get("displacement"),
                          scale=params.get("scale"))
    raise OptionsError(f"body params must be a BodyParams or a dict, got {type(params).__name__}")


@dataclass
class BodyModel:
    """SMPL-form body. Arrays are float64 (indices int64); see docs/contracts.md.

    v_template (V,3); shapedirs (V,3,B); J_template (J,3); J_shapedirs (J,3,B); weights (V,J);
    parents (J,) with -1 for the root (parents precede children); faces (F,3);
    posedirs (V,3,9*(J-1)) or None. The remaining fields are optional extras of the baked body.
    """
    v_template: np.ndarray
    shapedirs: np.ndarray
    J_template: np.ndarray
    J_shapedirs: np.ndarray
    weights: np.ndarray
    parents: np.ndarray
    faces: np.ndarray
    joint_names: list = field(default_factory=list)
    posedirs: np.ndarray | None = None
    uv: np.ndarray | None = None
    faces_uv: np.ndarray | None = None
    vertex_part24: np.ndarray | None = None
    mirror: np.ndarray | None = None
    face_region: np.ndarray | None = None
    region_names: list = field(default_factory=list)
    canonical: np.ndarray | None = None
    floor_y: float | None = None
    waist_loop: np.ndarray | None = None
    keypoint_regressor: object | None = None   # scipy.sparse CSR (K,V) or None
    keypoint_names: list = field(default_factory=list)
    extras: dict = field(default_factory=dict)  # everything else from the file (pheno sliders...)
    meta: dict = field(default_factory=dict)
    source: str | None = None

    def __post_init__(self):
        f64 = lambda a: None if a is None else np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        self.v_template = f64(self.v_template)
        self.shapedirs = f64(self.shapedirs)
        self.J_template = f64(self.J_template)
        self.J_shapedirs = f64(self.J_shapedirs)
        self.weights = f64(self.weights)
        self.posedirs = f64(self.posedirs)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        V, J = self.v_template.shape[0], self.J_template.shape[0]
        src = self.source or "body model"
        if self.v_template.shape != (V, 3) or self.shapedirs.shape[:2] != (V, 3):
            raise ModelFileError(f"{src}: v_template {self.v_template.shape} / shapedirs "
                                 f"{self.shapedirs.shape} do not agree on (V,3)")
        if self.J_shapedirs.shape != (J, 3, self.shapedirs.shape[2]):
            raise ModelFileError(f"{src}: J_shapedirs {self.J_shapedirs.shape} does not match "
                                 f"J={J}, B={self.shapedirs.shape[2]}")
        if self.weights.shape != (V, J):
            raise ModelFileError(f"{src}: weights {self.weights.shape}, expected {(V, J)}")
        if self.parents.shape != (J,) or self.parents[0] != -1 or np.any(
                self.parents[1:] >= np.arange(1, J)) or np.any(self.parents[1:] < 0):
            raise ModelFileError(f"{src}: parents must list the root (-1) first and every "
                                 f"parent before its child, got {self.parents.tolist()}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or self.faces.min() < 0 \
                or self.faces.max() >= V:
            raise ModelFileError(f"{src}: faces must be (F,3) indices into {V} vertices")
        if self.posedirs is not None and self.posedirs.shape != (V, 3, 9 * (J - 1)):
            raise ModelFileError(f"{src}: posedirs {self.posedirs.shape}, expected "
                                 f"{(V, 3, 9 * (J - 1))}")
        if self.canonical is None:
            self.canonical = self.v_template
        self.canonical = f64(self.canonical)
        # Flattened views for the hot path.
        self._sd_flat = self.shapedirs.reshape(3 * V, -1)
        self._pd_flat = None if self.posedirs is None else self.posedirs.reshape(3 * V, -1)

    # ---- sizes and derived quantities -------------------------------------------------------
    @property
    def V(self) -> int:
        return self.v_template.shape[0]

    @property
    def J(self) -> int:
        return self.J_template.shape[0]

    @property
    def B(self) -> int:
        return self.shapedirs.shape[2]

    @property
    def height(self) -> float:
        """Stature of the mean body in its rest pose, metres (extent along y)."""
        y = self.v_template[:, 1]
        return float(y.max() - y.min())

    def vertex_subset(self, idx) -> "BodyModel":
        """A model posing only the vertices ``idx`` (same joints and shape space; no faces
        worth the name): cheap Jacobian / preconditioner estimates on a sample of the surface."""
        idx = np.asarray(idx, dtype=np.int64)
        return BodyModel(v_template=self.v_template[idx], shapedirs=self.shapedirs[idx],
                         J_template=self.J_template, J_shapedirs=self.J_shapedirs,
                         weights=self.weights[idx], parents=self.parents,
                         faces=np.zeros((1, 3), dtype=np.int64), joint_names=self.joint_names,
                         posedirs=None if self.posedirs is None else self.posedirs[idx],
                         source=f"{self.source or 'body'} (subset of {len(idx)} vertices)")

    def zero_params(self) -> BodyParams:
        return BodyParams(pose=np.zeros((self.J, 3)), betas=np.zeros(self.B),
                          transl=np.zeros(3), displacement=None, scale=None)

    # ---- forward ---------------------------------------------------------------------------
    def _check(self, pose, betas, transl, displacement, scale):
        def arr(x, shape, name, default=None):
            if x is None:
                if default is None:
                    raise OptionsError(f"body forward: '{name}' is required")
                return default
            a = np.asarray(x, dtype=np.float64)
            if a.shape != shape:
                raise OptionsError(f"body forward: '{name}' must have shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise OptionsError(f"body forward: '{name}' contains NaN or inf")
            return a
        pose = arr(pose, (self.J, 3), "pose", np.zeros((self.J, 3)))
        betas = arr(betas, (self.B,), "betas", np.zeros(self.B))
        transl = arr(transl, (3,), "transl", np.zeros(3))
        disp = None if displacement is None else arr(displacement, (self.V, 3), "displacement")
        scale = None if scale is None else arr(scale, (3,), "scale")
        return pose, betas, transl, disp, scale

    def forward(self, pose=None, betas=None, transl=None, displacement=None, scale=None,
                keep_cache: bool = False) -> BodyOutput:
        """Pose the body. pose (J,3) axis-angle rad, betas (B,), transl (3,) m,
        displacement (V,3) m | None, scale (3,) | None. Missing pose/betas/transl are zeros.
        ``keep_cache`` keeps the intermediates so ``vjp(..., out=out)`` skips the recompute."""
        pose, betas, transl, disp, scale = self._check(pose, betas, transl, displacement, scale)
        V, J = self.V, self.J
        v = self.v_template + (self._sd_flat @ betas).reshape(V, 3)
        if disp is not None:
            v = v + disp
        Jr = self.J_template + np.einsum("jcb,b->jc", self.J_shapedirs, betas)
        R = rodrigues(pose)
        if self._pd_flat is not None:
            pf = (R[1:] - np.eye(3)).reshape(-1)
            v = v + (self._pd_flat @ pf).reshape(V, 3)
        Rg = np.empty((J, 3, 3))
        t = np.empty((J, 3))
        Rg[0], t[0] = R[0], Jr[0]
        par = self.parents
        for j in range(1, J):           # joints only (24); vertices are vectorised below
            p = par[j]
            Rg[j] = Rg[p] @ R[j]
            t[j] = Rg[p] @ (Jr[j] - Jr[p]) + t[p]
        trans = t - np.einsum("jab,jb->ja", Rg, Jr)            # skinning translation
        A = np.concatenate([Rg.reshape(J, 9), trans], axis=1)  # (J,12)
        Mv = self.weights @ A                                  # (V,12) blended transforms
        Mr = Mv[:, :9].reshape(V, 3, 3)
        vp = np.einsum("vab,vb->va", Mr, v) + Mv[:, 9:]
        s = np.ones(3) if scale is None else scale
        verts = vp * s + transl
        joints = t * s + transl
        T = np.zeros((J, 4, 4))
        T[:, :3, :3] = s[None, :, None] * Rg
        T[:, :3, 3] = trans * s + transl
        T[:, 3, 3] = 1.0
        cache = None
        if keep_cache:
            cache = dict(pose=pose, betas=betas, v=v, Jr=Jr, R=R, Rg=Rg, t=t, Mr=Mr, vp=vp, s=s,
                         has_disp=disp is not None, has_scale=scale is not None)
        return BodyOutput(vertices=verts, joints=joints, transforms=T, _cache=cache)

    __call__ = forward

    # ---- reverse mode ----------------------------------------------------------------------
    def vjp(self, params, d_vertices, d_joints=None, out: BodyOutput | None = None) -> dict:
        """Gradients of a scalar loss given its gradients w.r.t. the outputs.

        params: BodyParams or dict(pose, betas, transl, displacement, scale);
        d_vertices (V,3), d_joints (J,3) | None. ``out`` may be the BodyOutput of
        ``forward(..., keep_cache=True)`` for the same params (saves one forward).
        Returns dict(pose (J,3), betas (B,), transl (3,), displacement (V,3), scale (3,)).
        """
        p = _as_params(params)
        if out is None or out._cache is None:
            out = self.forward(p.pose, p.betas, p.transl, p.displacement, p.scale, keep_cache=True)
        c = out._cache
        V, J = self.V, self.J
        dV = np.asarray(d_vertices, dtype=np.float64)
        if dV.shape != (V, 3):
            raise OptionsError(f"body vjp: d_vertices must have shape {(V, 3)}, got {dV.shape}")
        dJo = np.zeros((J, 3)) if d_joints is None else np.asarray(d_joints, dtype=np.float64)
        if dJo.shape != (J, 3):
            raise OptionsError(f"body vjp: d_joints must have shape {(J, 3)}, got {dJo.shape}")
        s, vp, t, v, Jr, Rg, R = c["s"], c["vp"], c["t"], c["v"], c["Jr"], c["Rg"], c["R"]

        g_transl = dV.sum(0) + dJo.sum(0)
        g_scale = np.einsum("va,va->a", dV, vp) + np.einsum("ja,ja->a", dJo, t)
        dP = dV * s                      # w.r.t. posed (pre-scale) vertices
        dT = dJo * s                     # w.r.t. posed joint positions t

        # v_posed_i = Mr_i v_i + sum_j w_ij trans_j, with Mr_i = sum_j w_ij Rg_j.
        dv = np.einsum("vba,vb->va", c["Mr"], dP)               # Mr^T dP
        X = np.concatenate([(dP[:, :, None] * v[:, None, :]).reshape(V, 9), dP], axis=1)
        dA = self.weights.T @ X                                 # (J,12)
        dRg = dA[:, :9].reshape(J, 3, 3)
        dtr = dA[:, 9:]                                          # w.r.t. skinning translation
        # trans_j = t_j - Rg_j Jr_j
        dRg = dRg - dtr[:, :, None] * Jr[:, None, :]
        dt = dtr + dT
        dJr = -np.einsum("jba,jb->ja", Rg, dtr)
        dR = np.zeros((J, 3, 3))
        par = self.parents
        for j in range(J - 1, 0, -1):
            q = par[j]
            dR[j] = Rg[q].T @ dRg[j]
            dRg[q] += dRg[j] @ R[j].T + np.outer(dt[j], Jr[j] - Jr[q])
            dt[q] += dt[j]
            g = Rg[q].T @ dt[j]
            dJr[j] += g
            dJr[q] -= g
        dR[0] = dRg[0]
        dJr[0] += dt[0]

        if self._pd_flat is not None:
            dpf = self._pd_flat.T @ dv.reshape(-1)
            dR[1:] += dpf.reshape(J - 1, 3, 3)
        g_pose = rodrigues_vjp(c["pose"], dR)
        g_betas = self._sd_flat.T @ dv.reshape(-1) + np.einsum("jcb,jc->b", self.J_shapedirs, dJr)
        return dict(pose=g_pose, betas=g_betas, transl=g_transl, displacement=dv, scale=g_scale)

    # ---- extras ----------------------------------------------------------------------------
    def keypoints(self, vertices: np.ndarray) -> np.ndarray:
        """Keypoints (K,3) regressed from vertices (V,3) of this topology (COCO-23 for the default body)."""
        if self.keypoint_regressor is None:
            raise ModelFileError(f"{self.source or 'body model'}: has no keypoint regressor")
        return np.asarray(self.keypoint_regressor @ np.asarray(vertices, dtype=np.float64))

    def surface_points(self, face_id: np.ndarray, bary: np.ndarray, vertices=None) -> np.ndarray:
        """Points (N,3) at (face_id (N,), bary (N,3)) on ``vertices`` (default: canonical)."""
        verts = self.canonical if vertices is None else vertices
        tri = verts[self.faces[np.asarray(face_id, dtype=np.int64)]]
        return np.einsum("nk,nkc->nc", np.asarray(bary, dtype=np.float64), tri)

    def betas_from_phenotype(self, **phenotype) -> np.ndarray:
        """Betas (B,) of an Anny phenotype, e.g. ``gender=1, age=0.7, weight=0.8`` (each in [0,1],
        missing ones 0.5). Only for the baked default body."""
        from .phenotype import betas_from_phenotype
        return betas_from_phenotype(self, **phenotype)
