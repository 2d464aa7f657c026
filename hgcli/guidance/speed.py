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
def _segment_twists(q: F64, dq: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                    seg: F64, joint: F64, motion: F64, w: F64, b: F64) -> None:
    """Per segment s, the velocity field of its points is ``v(p) = w[s] x p + b[s]``.

    ``w``, ``b`` (n + 1, 3) are filled for joint values ``q`` and joint velocities ``dq``
    (n,): segment s moves with joints 0 .. s - 1, a revolute joint j adding
    ``dq_j a_j x (p - o_j)``, a prismatic one ``dq_j a_j``.
    """
    n = q.shape[0]
    chain_frames(q, origins, axes, prismatic, seg, joint, motion)
    for c in range(3):
        w[0, c] = 0.0
        b[0, c] = 0.0
    for j in range(n):
        jf = joint[j]
        a0 = jf[0, 0] * axes[j, 0] + jf[0, 1] * axes[j, 1] + jf[0, 2] * axes[j, 2]
        a1 = jf[1, 0] * axes[j, 0] + jf[1, 1] * axes[j, 1] + jf[1, 2] * axes[j, 2]
        a2 = jf[2, 0] * axes[j, 0] + jf[2, 1] * axes[j, 1] + jf[2, 2] * axes[j, 2]
        d = dq[j]
        if prismatic[j]:
            w[j + 1, 0], w[j + 1, 1], w[j + 1, 2] = w[j, 0], w[j, 1], w[j, 2]
            b[j + 1, 0] = b[j, 0] + d * a0
            b[j + 1, 1] = b[j, 1] + d * a1
            b[j + 1, 2] = b[j, 2] + d * a2
        else:
            o0, o1, o2 = jf[0, 3], jf[1, 3], jf[2, 3]
            w[j + 1, 0] = w[j, 0] + d * a0
            w[j + 1, 1] = w[j, 1] + d * a1
            w[j + 1, 2] = w[j, 2] + d * a2
            # - d a x o
            b[j + 1, 0] = b[j, 0] - d * (a1 * o2 - a2 * o1)
            b[j + 1, 1] = b[j, 1] - d * (a2 * o0 - a0 * o2)
            b[j + 1, 2] = b[j, 2] - d * (a0 * o1 - a1 * o0)


@jit
def _fastest(seg: F64, w: F64, b: F64, points: F64, point_seg: I64) -> float:
    best = 0.0
    for k in range(points.shape[0]):
        s = point_seg[k]
        f = seg[s]
        px = f[0, 0] * points[k, 0] + f[0, 1] * points[k, 1] + f[0, 2] * points[k, 2] + f[0, 3]
        py = f[1, 0] * points[k, 0] + f[1, 1] * points[k, 1] + f[1, 2] * points[k, 2] + f[1, 3]
        pz = f[2, 0] * points[k, 0] + f[2, 1] * points[k, 1] + f[2, 2] * points[k, 2] + f[2, 3]
        v0 = w[s, 1] * pz - w[s, 2] * py + b[s, 0]
        v1 = w[s, 2] * px - w[s, 0] * pz + b[s, 1]
        v2 = w[s, 0] * py - w[s, 1] * px + b[s, 2]
        best = max(best, v0 * v0 + v1 * v1 + v2 * v2)
    return math.sqrt(best)


@jit
def max_point_speeds(q: F64, dq: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                     points: F64, point_seg: I64) -> F64:
    """The speed of the fastest check point per sample: ``q``, ``dq`` (M, n) → (M,) m/s."""
    m, n = q.shape
    out = np.zeros(m)
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    w = np.empty((n + 1, 3))
    b = np.empty((n + 1, 3))
    for t in range(m):
        moving = False
        for j in range(n):
            if dq[t, j] != 0.0:
                moving = True
        if not moving:
            continue
        _segment_twists(q[t], dq[t], origins, axes, prismatic, seg, joint, motion, w, b)
        out[t] = _fastest(seg, w, b, points, point_seg)
    return out


@jit
def plan_limits(q: F64, delta: F64, vlim: F64, budget: float, origins: F64, axes: F64,
                prismatic: NDArray[np.bool_], points: F64, point_seg: I64, out: F64) -> None:
    """Joint velocity limits ``out`` (n,) for a plan from ``q`` toward ``q + delta`` (n,).

    ``out_j = min(vlim_j, c |delta_j|)``: the joints share one cruise time, so the motion
    follows ``delta``; ``c`` makes the fastest check point move at ``budget`` m/s along it.
    """
    n = q.shape[0]
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    w = np.empty((n + 1, 3))
    b = np.empty((n + 1, 3))
    _segment_twists(q, delta, origins, axes, prismatic, seg, joint, motion, w, b)
    along = _fastest(seg, w, b, points, point_seg)
    c = budget / along if along > 0.0 else math.inf
    for j in range(n):
        out[j] = min(vlim[j], c * abs(delta[j]))
