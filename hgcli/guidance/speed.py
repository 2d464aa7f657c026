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

from hgcli.arrays import I64
from hgcli.guidance._jit import jit
from hgcli.guidance.kinematics import chain_frames
from hgcli.robot.model import F64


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
def fastest_point_speed(q: F64, dq: F64, origins: F64, axes: F64,
                        prismatic: NDArray[np.bool_], points: F64, point_seg: I64) -> float:
    """The speed of the fastest check point of one sample: ``q``, ``dq`` (n,) → m/s."""
    n = q.shape[0]
    moving = False
    for j in range(n):
        if dq[j] != 0.0:
            moving = True
    if not moving:
        return 0.0
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    w = np.empty((n + 1, 3))
    b = np.empty((n + 1, 3))
    _segment_twists(q, dq, origins, axes, prismatic, seg, joint, motion, w, b)
    return _fastest(seg, w, b, points, point_seg)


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
def plan_limits(q: F64, target: F64, vlim: F64, budget: float, origins: F64, axes: F64,
                prismatic: NDArray[np.bool_], points: F64, point_seg: I64, out: F64) -> None:
    """Joint velocity limits ``out`` (n,) for a plan from ``q`` toward ``target`` (n,).

    ``out_j = max(min(vlim_j, c |delta_j|), 1e-9)`` with ``delta = target - q``: the joints
    share one cruise time, so the motion follows ``delta``; ``c`` makes the fastest check
    point move at ``budget`` m/s along it. The floor keeps ruckig's limits positive for
    joints that do not move.
    """
    n = q.shape[0]
    delta = np.empty(n)
    for j in range(n):
        delta[j] = target[j] - q[j]
    along = _sample_speed(q, delta.reshape(1, n), origins, axes, prismatic, points,
                          point_seg, np.empty((1, n + 1, 12)), np.empty((1, 6)))
    c = budget / along if along > 0.0 else math.inf
    for j in range(n):
        out[j] = max(min(vlim[j], c * abs(delta[j])), 1e-9)


@jit
def _sample_speed(q: F64, dq: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                  points: F64, point_seg: I64, frames: F64, twists: F64) -> float:
    """The fastest check point's speed (m/s) at joint values ``q`` (n,) over the joint
    velocity rows ``dq`` (K, n): the chain is computed once for all rows.

    The same quantity as :func:`max_point_speeds` (whose chain uses 4x4 products and is
    the independent check in :mod:`hgcli.guidance.safety`), computed for the generator's
    per-plan verification with the chain in scalars. A point ``c`` of segment s (in its
    frame) moves at ``w x (R c + t) + b = A c + d`` with ``A = [w]x R``, ``d = w x t + b``:
    ``frames`` (K, n + 1, 12) gets each segment's A (row-major) and d per row, so a check
    point costs one 3x3 product per row. ``twists`` (K, 6) holds each row's running
    (w, b).
    """
    n = q.shape[0]
    rows = dq.shape[0]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    t0, t1, t2 = 0.0, 0.0, 0.0
    for r in range(rows):
        for c in range(6):
            twists[r, c] = 0.0
        for c in range(12):
            frames[r, 0, c] = 0.0     # the base does not move: A = 0, d = 0
    for k in range(n):
        o = origins[k]
        # the joint's frame: segment frame times the fixed joint origin
        j00 = r00 * o[0, 0] + r01 * o[1, 0] + r02 * o[2, 0]
        j01 = r00 * o[0, 1] + r01 * o[1, 1] + r02 * o[2, 1]
        j02 = r00 * o[0, 2] + r01 * o[1, 2] + r02 * o[2, 2]
        j10 = r10 * o[0, 0] + r11 * o[1, 0] + r12 * o[2, 0]
        j11 = r10 * o[0, 1] + r11 * o[1, 1] + r12 * o[2, 1]
        j12 = r10 * o[0, 2] + r11 * o[1, 2] + r12 * o[2, 2]
        j20 = r20 * o[0, 0] + r21 * o[1, 0] + r22 * o[2, 0]
        j21 = r20 * o[0, 1] + r21 * o[1, 1] + r22 * o[2, 1]
        j22 = r20 * o[0, 2] + r21 * o[1, 2] + r22 * o[2, 2]
        u0 = r00 * o[0, 3] + r01 * o[1, 3] + r02 * o[2, 3] + t0
        u1 = r10 * o[0, 3] + r11 * o[1, 3] + r12 * o[2, 3] + t1
        u2 = r20 * o[0, 3] + r21 * o[1, 3] + r22 * o[2, 3] + t2
        x, y, z = axes[k, 0], axes[k, 1], axes[k, 2]
        a0 = j00 * x + j01 * y + j02 * z          # the axis in the base frame
        a1 = j10 * x + j11 * y + j12 * z
        a2 = j20 * x + j21 * y + j22 * z
        if prismatic[k]:
            for r in range(rows):
                d = dq[r, k]
                twists[r, 3] += d * a0
                twists[r, 4] += d * a1
                twists[r, 5] += d * a2
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = j00, j01, j02, j10, j11, j12, \
                j20, j21, j22
            t0, t1, t2 = u0 + a0 * q[k], u1 + a1 * q[k], u2 + a2 * q[k]
        else:
            m0 = a1 * u2 - a2 * u1                # a x o
            m1 = a2 * u0 - a0 * u2
            m2 = a0 * u1 - a1 * u0
            for r in range(rows):
                d = dq[r, k]
                twists[r, 0] += d * a0
                twists[r, 1] += d * a1
                twists[r, 2] += d * a2
                twists[r, 3] -= d * m0            # - d a x o
                twists[r, 4] -= d * m1
                twists[r, 5] -= d * m2
            sn, cs = math.sin(q[k]), math.cos(q[k])
            vc = 1.0 - cs
            m00, m01, m02 = cs + x * x * vc, x * y * vc - z * sn, x * z * vc + y * sn
            m10, m11, m12 = y * x * vc + z * sn, cs + y * y * vc, y * z * vc - x * sn
            m20, m21, m22 = z * x * vc - y * sn, z * y * vc + x * sn, cs + z * z * vc
            r00 = j00 * m00 + j01 * m10 + j02 * m20
            r01 = j00 * m01 + j01 * m11 + j02 * m21
            r02 = j00 * m02 + j01 * m12 + j02 * m22
            r10 = j10 * m00 + j11 * m10 + j12 * m20
            r11 = j10 * m01 + j11 * m11 + j12 * m21
            r12 = j10 * m02 + j11 * m12 + j12 * m22
            r20 = j20 * m00 + j21 * m10 + j22 * m20
            r21 = j20 * m01 + j21 * m11 + j22 * m21
            r22 = j20 * m02 + j21 * m12 + j22 * m22
            t0, t1, t2 = u0, u1, u2
        for r in range(rows):
            w0, w1, w2 = twists[r, 0], twists[r, 1], twists[r, 2]
            f = frames[r, k + 1]
            f[0] = w1 * r20 - w2 * r10        # A = [w]x R
            f[1] = w1 * r21 - w2 * r11
            f[2] = w1 * r22 - w2 * r12
            f[3] = w2 * r00 - w0 * r20
            f[4] = w2 * r01 - w0 * r21
            f[5] = w2 * r02 - w0 * r22
            f[6] = w0 * r10 - w1 * r00
            f[7] = w0 * r11 - w1 * r01
            f[8] = w0 * r12 - w1 * r02
            f[9] = w1 * t2 - w2 * t1 + twists[r, 3]     # d = w x t + b
            f[10] = w2 * t0 - w0 * t2 + twists[r, 4]
            f[11] = w0 * t1 - w1 * t0 + twists[r, 5]
    best = 0.0
    for r in range(rows):
        for i in range(points.shape[0]):
            f = frames[r, point_seg[i]]
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            v0 = f[0] * x + f[1] * y + f[2] * z + f[9]
            v1 = f[3] * x + f[4] * y + f[5] * z + f[10]
            v2 = f[6] * x + f[7] * y + f[8] * z + f[11]
            best = max(best, v0 * v0 + v1 * v1 + v2 * v2)
    return math.sqrt(best)


@jit
def window_speed(samples: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                 points: F64, point_seg: I64, inv_jerk: F64) -> float:
    """The fastest check point over sampled commands ``samples`` (M, 3, n) (rows of
    position, velocity, acceleration, as a plan's ``at_time`` gives them) **and over the
    stop that can follow each of them**, m/s.

    A stop from ``(v, a)`` cannot avoid the rise in velocity that the acceleration still
    carries (jerk is limited). :func:`hgcli.guidance.stop.collinear_stop` ramps every
    joint's acceleration to zero in the same time ``T = max_j |a_j| / j_j`` (``inv_jerk``
    (n,) holds ``1 / j_j``; zeros leave the stop out), so the joint velocities move on the
    segment from ``v`` to ``v + a T / 2`` and then shrink along it to zero. The link speed
    being convex in the joint velocities, the stop is never faster than the larger of the
    two ends at the state's joint values: both are checked. For the generator's
    verification: one compiled call on the buffer the samples were written into (no
    per-row copies), the chain in scalars (:func:`_sample_speed`).
    """
    m = samples.shape[0]
    n = samples.shape[2]
    frames = np.empty((2, n + 1, 12))
    twists = np.empty((2, 6))
    rows = np.empty((2, n))
    best = 0.0
    for t in range(m):
        moving = False
        ramp = 0.0
        for j in range(n):
            if samples[t, 1, j] != 0.0:
                moving = True
            ramp = max(ramp, abs(samples[t, 2, j]) * inv_jerk[j])
        if not moving and ramp == 0.0:
            continue
        k = 1
        for j in range(n):
            rows[0, j] = samples[t, 1, j]
        if ramp > 0.0:
            k = 2
            for j in range(n):
                rows[1, j] = samples[t, 1, j] + 0.5 * ramp * samples[t, 2, j]
        best = max(best, _sample_speed(samples[t, 0], rows[:k], origins, axes, prismatic,
                                       points, point_seg, frames, twists))
    return best
