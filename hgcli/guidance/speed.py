"""Cartesian speeds of the robot's links, for the speed limit and its verification.

Every link's geometry lies inside the bounding box of its hull (``ZoneSet.check_points``);
the speed of a point of a rigid body is convex in the point, so the fastest point of a link
is never faster than the fastest corner of its box, and checking the corners (and the
tip) checks every point of every link.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance._jit import jit
from hgcli.guidance.decomposition import chain_frames
from hgcli.robot.model import F64

I64 = NDArray[np.int64]


@jit
def max_point_speeds(q: F64, dq: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                     points: F64, point_seg: I64) -> F64:
    """The speed of the fastest check point per sample: ``q``, ``dq`` (M, n) → (M,) m/s."""
    m, n = q.shape
    out = np.zeros(m)
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    lin = np.empty((n, 3))
    for t in range(m):
        moving = False
        for j in range(n):
            if dq[t, j] != 0.0:
                moving = True
        if not moving:
            continue
        chain_frames(q[t], origins, axes, prismatic, seg, joint, motion)
        best = 0.0
        for k in range(points.shape[0]):
            s = point_seg[k]
            f = seg[s]
            p = np.empty(3)
            for c in range(3):
                p[c] = (f[c, 0] * points[k, 0] + f[c, 1] * points[k, 1]
                        + f[c, 2] * points[k, 2] + f[c, 3])
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
            for j in range(s):
                jf = joint[j]
                a0 = jf[0, 0] * axes[j, 0] + jf[0, 1] * axes[j, 1] + jf[0, 2] * axes[j, 2]
                a1 = jf[1, 0] * axes[j, 0] + jf[1, 1] * axes[j, 1] + jf[1, 2] * axes[j, 2]
                a2 = jf[2, 0] * axes[j, 0] + jf[2, 1] * axes[j, 1] + jf[2, 2] * axes[j, 2]
                if prismatic[j]:
                    lin[j, 0], lin[j, 1], lin[j, 2] = a0, a1, a2
                else:
                    r0, r1, r2 = p[0] - jf[0, 3], p[1] - jf[1, 3], p[2] - jf[2, 3]
                    lin[j, 0] = a1 * r2 - a2 * r1
                    lin[j, 1] = a2 * r0 - a0 * r2
                    lin[j, 2] = a0 * r1 - a1 * r0
                v0 += lin[j, 0] * dq[t, j]
                v1 += lin[j, 1] * dq[t, j]
                v2 += lin[j, 2] * dq[t, j]
            best = max(best, math.sqrt(v0 * v0 + v1 * v1 + v2 * v2))
        out[t] = best
    return out



@jit
def direction_speed(q: F64, delta: F64, origins: F64, axes: F64,
                    prismatic: NDArray[np.bool_], points: F64, point_seg: I64) -> float:
    """The fastest check point's speed (m/s) for joint velocity ``delta`` (n,) at ``q`` (n,)."""
    qq = np.empty((1, q.shape[0]))
    dd = np.empty((1, q.shape[0]))
    qq[0] = q
    dd[0] = delta
    return float(max_point_speeds(qq, dd, origins, axes, prismatic, points, point_seg)[0])
