"""A voxel signed-distance field for colliders whose triangles cannot say inside from outside.

Real characters (robots, kitbashed game meshes) are concatenations of parts: non-manifold,
two-sided sheets, inconsistent winding, parts buried inside other parts.  Normal-based signs
fail there (a point inside the arm can be nearest to a face of a link that is itself inside
the arm).  :class:`VoxelSDF` takes the solid from :class:`sdk.geometry.VoxelInside`
(flood fill from the border plus axis-ray enclosure, so open shells count), and turns it
into a signed distance by two Euclidean distance transforms.  The solver uses it only for
the sign and, deep inside, for the escape direction; near the surface the exact closest
point on the triangles still gives the distance.  A character that is one closed,
consistently wound surface gets a coarser field without the enclosure rule (the solver's
``sdf_voxel``): cloth deep inside still finds its way out (the demo's badly fitted drape kept
37 vertices inside without any field), at a sixth of the cost.
"""
from __future__ import annotations

import numpy as np


class VoxelSDF:
    """phi(x) in metres: negative inside the character's solid, positive outside, accurate to
    about one voxel ``h``.  Built once per static collider (about 1-2 s for 40k faces at
    h = 6 mm)."""

    def __init__(self, vertices, faces, h: float = 0.006, enclosure: bool = True):
        """``enclosure``: open shells count as solid (VoxelInside); off for closed surfaces."""
        from scipy import ndimage

        from ...geometry import VoxelInside

        vi = VoxelInside.build(vertices, faces, h=h, enclosure=enclosure)
        solid = vi.inside | vi.band
        phi = ndimage.distance_transform_edt(~solid) - ndimage.distance_transform_edt(solid)
        # the solid's boundary voxels sit on the surface band: shift by half a voxel so the
        # zero level runs between solid and empty voxels
        self.phi = ((phi + np.where(solid, 0.5, -0.5)) * vi.h).astype(np.float32)
        self.origin = vi.origin + 0.5 * vi.h          # voxel centres
        self.h = float(vi.h)
        self.shape = np.array(self.phi.shape)

    @classmethod
    def from_grid(cls, phi: np.ndarray, origin: np.ndarray, h: float) -> "VoxelSDF":
        """Rebuild from a stored grid: phi (X,Y,Z) m, origin (3,) m of voxel (0,0,0)'s centre."""
        self = cls.__new__(cls)
        self.phi = np.asarray(phi, dtype=np.float32)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.h = float(h)
        self.shape = np.array(self.phi.shape)
        return self

    def sample(self, points: np.ndarray):
        """Trilinear phi (M,) and its gradient (M,3) (unnormalised) at points (M,3); outside
        the grid phi is large and positive."""
        g = (np.asarray(points, np.float64) - self.origin) / self.h
        i0 = np.floor(g).astype(np.int64)
        out = np.any((i0 < 0) | (i0 >= self.shape - 1), axis=1)
        i0 = np.clip(i0, 0, self.shape - 2)
        t = np.clip(g - i0, 0.0, 1.0)
        # the 8 corners in one gather from the flat grid (corner order a, b, d as c[:, a, b, d])
        sy, sz = int(self.shape[1]), int(self.shape[2])
        base = (i0[:, 0] * sy + i0[:, 1]) * sz + i0[:, 2]
        offs = np.array([(a * sy + b) * sz + d for a in (0, 1) for b in (0, 1) for d in (0, 1)])
        c = np.take(self.phi.reshape(-1), base[:, None] + offs).astype(np.float64).reshape(-1, 2, 2, 2)
        tx, ty, tz = t[:, 0, None, None], t[:, 1, None], t[:, 2]
        cx = c[:, 0] * (1 - tx) + c[:, 1] * tx                  # (M,2,2)
        cxy = cx[:, 0] * (1 - ty) + cx[:, 1] * ty               # (M,2)
        val = cxy[:, 0] * (1 - tz) + cxy[:, 1] * tz
        gx = ((c[:, 1] - c[:, 0]) * np.stack([(1 - t[:, 1:2]), t[:, 1:2]], 1)
              * np.stack([(1 - t[:, 2:]), t[:, 2:]], 2)).sum((1, 2))
        dy = cx[:, 1] - cx[:, 0]
        gy = dy[:, 0] * (1 - t[:, 2]) + dy[:, 1] * t[:, 2]
        gz = cxy[:, 1] - cxy[:, 0]
        grad = np.stack([gx, gy, gz], 1) / self.h
        val = np.where(out, 1.0, val)
        grad = np.where(out[:, None], 0.0, grad)
        return val, grad
