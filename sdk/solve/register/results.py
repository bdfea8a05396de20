"""Result dataclasses of the registration. Flat dataclasses saved with
:func:`sdk.results.save_result` (arrays in the npz, the rest in its JSON header); ``save`` /
``load`` are kept because the pipeline's stage cache calls them."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...results import load_result, save_result


class _FitResult:
    """What both fits share: the final NLopt stop reason and npz save / load."""

    @property
    def stop_reason(self) -> str:
        return self.stats.get("stop_reason", "")

    def save(self, path):
        return save_result(self, str(path))

    @classmethod
    def load(cls, path):
        return load_result(cls, str(path))


@dataclass
class ProxyFit(_FitResult):
    """The proxy fitted inside a garment. theta_c (J,3) axis-angle rad, beta_c (B,), transl (3,) m
    (scale 1, no displacement). ``stats``: loss parts, per-stage NLopt stop reasons, evaluations,
    seconds, proxy vertices left outside the garment."""
    theta_c: np.ndarray
    beta_c: np.ndarray
    transl: np.ndarray
    stats: dict = field(default_factory=dict)
    input_hash: str = ""
    options_hash: str = ""

    # body-parameter names (sdk.body / sdk.solve.transition read these)
    pose = property(lambda self: self.theta_c)
    betas = property(lambda self: self.beta_c)
    displacement = property(lambda self: None)
    scale = property(lambda self: None)

    def params(self) -> dict:
        return dict(pose=self.theta_c, betas=self.beta_c, transl=self.transl,
                    displacement=None, scale=None)

    def vertices(self, body) -> np.ndarray:
        return body.forward(self.theta_c, self.beta_c, self.transl).vertices

    def warnings(self) -> list:
        """What a result should say about this fit: a proxy outside the body population (see
        sdk.solve.register.common.plausibility) is never passed on silently."""
        p = self.stats.get("plausibility")
        if not p or p.get("ok", True):
            return []
        return [f"garment fit: the proxy fitted inside the garment is not a plausible body (max |beta| "
                f"{p['max_abs_beta']:.2f} > {p['beta_abs_bound']:.1f} or ||beta|| {p['beta_norm']:.2f} > "
                f"{p['beta_norm_bound']:.2f} or joint limits exceeded by {p['pose_limit_excess_rad']:.2f} rad "
                f"at {p['worst_joint']}{', after a retry' if p.get('retried') else ''}); the drape may be wrong"]


@dataclass
class ProxyDFit(_FitResult):
    """Proxy+D fitted to a character. theta_b (J,3) rad, beta_b (B,), d (V,3) m rest-frame
    displacement, s (3,) per-axis scale about the origin after posing, transl (3,) m."""
    theta_b: np.ndarray
    beta_b: np.ndarray
    d: np.ndarray
    s: np.ndarray
    transl: np.ndarray
    stats: dict = field(default_factory=dict)
    input_hash: str = ""
    options_hash: str = ""

    pose = property(lambda self: self.theta_b)
    betas = property(lambda self: self.beta_b)
    displacement = property(lambda self: self.d)
    scale = property(lambda self: self.s)

    def params(self) -> dict:
        return dict(pose=self.theta_b, betas=self.beta_b, transl=self.transl,
                    displacement=self.d, scale=self.s)

    def vertices(self, body) -> np.ndarray:
        return body.forward(self.theta_b, self.beta_b, self.transl, self.d, self.s).vertices

