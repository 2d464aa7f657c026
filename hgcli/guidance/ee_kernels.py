"""Compiled kernel of end-effector drag: the orientation task's share of a speed budget.

Kept out of :mod:`hgcli.guidance.ee_drag` so that importing the drag's config (the CLI
does, for ``--help``) does not import numba; :class:`~hgcli.guidance.ee_drag.EeDrag`
imports this only when it has speed points.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance._jit import jit

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@jit
def orientation_share(seg: F64, origins: F64, dirs: F64, prismatic: NDArray[np.bool_],
                      points: F64, point_seg: I64, dq_p: F64, d_o: F64,
                      budget: float) -> float:
    """The largest α in [0, 1] such that the joint step ``dq_p + α d_o`` (n,) moves no
    point farther than ``budget`` (m), to first order; 0 when ``dq_p`` alone does.

    ``seg`` (n + 1, 4, 4) segment2base, ``origins`` and ``dirs`` (n, 3) the joint axes in
    the base frame (:meth:`ChainKinematics.frames`); ``points`` (P, 3) in the frames of
    segments ``point_seg`` (P,) (``ZoneSet.check_points``: every link point is at most as
    fast as the fastest of them). A segment's points move as ``w × p + b``, with ``w``
    and ``b`` summed over the joints before it (``d a`` and ``−d a × o`` for a revolute
    joint turning by ``d``, ``d a`` in ``b`` for a prismatic one), so each point's motion
    is ``u + α v`` and ``|u + α v| ≤ budget`` is a quadratic inequality in α.
    """
    n = dq_p.shape[0]
    w = np.zeros((2, n + 1, 3))
    b = np.zeros((2, n + 1, 3))
    for j in range(n):
        ax, ay, az = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        ox, oy, oz = origins[j, 0], origins[j, 1], origins[j, 2]
        for k in range(2):
            d = dq_p[j] if k == 0 else d_o[j]
            if prismatic[j]:
                for c in range(3):
                    w[k, j + 1, c] = w[k, j, c]
                b[k, j + 1, 0] = b[k, j, 0] + d * ax
                b[k, j + 1, 1] = b[k, j, 1] + d * ay
                b[k, j + 1, 2] = b[k, j, 2] + d * az
            else:
                w[k, j + 1, 0] = w[k, j, 0] + d * ax
                w[k, j + 1, 1] = w[k, j, 1] + d * ay
                w[k, j + 1, 2] = w[k, j, 2] + d * az
                b[k, j + 1, 0] = b[k, j, 0] - d * (ay * oz - az * oy)
                b[k, j + 1, 1] = b[k, j, 1] - d * (az * ox - ax * oz)
                b[k, j + 1, 2] = b[k, j, 2] - d * (ax * oy - ay * ox)
    b2 = budget * budget
    alpha = 1.0
    u = np.empty(3)
    v = np.empty(3)
    for i in range(points.shape[0]):
        s = point_seg[i]
        f = seg[s]
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        px = f[0, 0] * x + f[0, 1] * y + f[0, 2] * z + f[0, 3]
        py = f[1, 0] * x + f[1, 1] * y + f[1, 2] * z + f[1, 3]
        pz = f[2, 0] * x + f[2, 1] * y + f[2, 2] * z + f[2, 3]
        for k in range(2):
            out = u if k == 0 else v
            out[0] = w[k, s, 1] * pz - w[k, s, 2] * py + b[k, s, 0]
            out[1] = w[k, s, 2] * px - w[k, s, 0] * pz + b[k, s, 1]
            out[2] = w[k, s, 0] * py - w[k, s, 1] * px + b[k, s, 2]
        uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
        if uu >= b2:
            return 0.0
        uv = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
        vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        if vv > 1e-30:
            root = (-uv + math.sqrt(max(uv * uv - vv * (uu - b2), 0.0))) / vv
            alpha = min(alpha, root)
    return max(alpha, 0.0)
