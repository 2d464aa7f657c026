"""Point-to-plane ICP with a robust kernel, in numpy: open3d's algorithm without open3d.

Loading open3d costs a ``hgcli register`` process about 0.6 s, more than half of what
the registration itself takes, for an ICP of a few thousand points. This is the same
algorithm as open3d's ``registration_icp`` with ``TransformationEstimationPointToPlane``
(open3d 0.20, ``pipelines/registration/Registration.cpp``, ``TransformationEstimation.cpp``,
``RobustKernel.cpp``, ``utility/Eigen.cpp``), step for step:

- correspondences: each source point's nearest target point, kept when its squared
  distance is below the gate's square (open3d's hybrid search with one neighbour);
  fitness = kept / source points, inlier RMSE = RMS of the kept point-to-point distances;
- one Gauss-Newton step per iteration on the residuals r = (s - t) . n_t, rows
  J = (s x n_t, n_t), each weighted by the kernel, solved as JᵀWJ x = -JᵀWr;
- the step becomes R = Rz(x2) Ry(x1) Rx(x0), t = x[3:], applied on the left;
- stop after ``iterations`` or when fitness and RMSE both change by less than 1e-7.

The nearest neighbours come from the level's scene tree, the one its fitness already
queries (a bounded exact nearest search, like open3d's). tests/registration/
test_open3d_free.py checks the poses against open3d's own ICP, which stays the reference.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.frames import F64
from hgcli.registration.config import Kernel

_RELATIVE = 1e-7  # open3d's ICPConvergenceCriteria as seeded.icp sets it


def kernel_weights(kind: Kernel, residual: F64, k: float) -> F64:
    """The robust kernel's weight per residual (open3d's RobustKernel ``Weight``)."""
    e = np.abs(residual)
    if kind == "tukey":
        w: F64 = np.where(e > k, 0.0, (1.0 - (e / k) ** 2) ** 2)
        return w
    if kind == "huber":
        return np.where(e > k, k / np.maximum(e, 1e-300), 1.0)
    if kind == "cauchy":
        return 1.0 / (1.0 + (residual / k) ** 2)
    return np.ones_like(residual)


def _step_matrix(x: NDArray[np.float64]) -> F64:
    """open3d's TransformVector6dToMatrix4d: Rz(x2) Ry(x1) Rx(x0), translation x[3:]."""
    ca, sa = np.cos(x[0]), np.sin(x[0])
    cb, sb = np.cos(x[1]), np.sin(x[1])
    cc, sc = np.cos(x[2]), np.sin(x[2])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    rz = np.array([[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]])
    out = np.eye(4)
    out[:3, :3] = rz @ ry @ rx
    out[:3, 3] = x[3:]
    return out


def point_to_plane_icp(tree: Any, target: F64, target_normals: F64, source: F64,
                       init: F64, *, max_correspondence: float, kernel: Kernel,
                       kernel_k: float, iterations: int) -> F64:
    """Refine ``init`` (source2target, (4, 4)) by point-to-plane ICP; returns source2target.

    ``tree`` is a nearest-neighbour index over ``target`` (T, 3) with the query API of
    scipy's ``cKDTree`` (distances, indices; inf past the bound), with unit normals
    ``target_normals`` (T, 3); ``source`` (S, 3). ``kernel_k`` is the kernel's width (m).
    """
    gate2 = max_correspondence * max_correspondence
    transform = np.array(init, dtype=np.float64)
    pts = source @ transform[:3, :3].T + transform[:3, 3]

    def match(p: F64) -> tuple[NDArray[np.intp], NDArray[np.intp], float, float]:
        dist, idx = tree.query(p, k=1, distance_upper_bound=max_correspondence)
        d2 = np.asarray(dist, dtype=np.float64) ** 2
        keep = np.flatnonzero(d2 < gate2)
        if len(keep) == 0:
            return keep, keep, 0.0, 0.0
        return (keep, np.asarray(idx, dtype=np.intp)[keep], len(keep) / len(p),
                float(np.sqrt(d2[keep].sum() / len(keep))))

    src, tgt, fit, rmse = match(pts)
    for _ in range(iterations):
        if len(src) == 0:
            step = np.eye(4)
        else:
            s, t, n = pts[src], target[tgt], target_normals[tgt]
            r = np.einsum("ij,ij->i", s - t, n)
            w = kernel_weights(kernel, r, kernel_k)
            jac = np.concatenate([np.cross(s, n), n], axis=1)
            jtj = (jac * w[:, None]).T @ jac
            jtr = jac.T @ (w * r)
            try:
                x = np.linalg.solve(jtj, -jtr)
                step = _step_matrix(x) if np.all(np.isfinite(x)) else np.eye(4)
            except np.linalg.LinAlgError:
                step = np.eye(4)
        transform = step @ transform
        pts = pts @ step[:3, :3].T + step[:3, 3]
        before_fit, before_rmse = fit, rmse
        src, tgt, fit, rmse = match(pts)
        if abs(before_fit - fit) < _RELATIVE and abs(before_rmse - rmse) < _RELATIVE:
            break
    return transform
