"""Compiled kernels of end-effector drag: one frame's DLS step in one call.

:func:`drag_step` is :meth:`hgcli.guidance.ee_drag.EeDrag.drag` (and ``solve``) as one
numba kernel: kinematics and Jacobian, the target's motion and slip, the two-task damped
least squares with the condition-number slow-down, the null-space motion, the joint limits
and the orientation's share of the speed budget (:func:`orientation_share`). The numpy
methods of ``EeDrag`` stay as the oracle (``EeDrag(compiled=False)``; the tests compare
the two). From Python the drag cost about 0.4 ms a frame, 2 µs per small numpy call.

Kept out of :mod:`hgcli.guidance.ee_drag` so that importing the drag's config (the CLI
does, for ``--help``) does not import numba; ``EeDrag`` imports this when it is built.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64, I64
from hgcli.guidance._jit import jit
from hgcli.guidance.kinematics import chain_frames

if TYPE_CHECKING:
    from hgcli.guidance.config import EeDragConfig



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


# Slots of the drag kernel's parameter vector (drag_params) and of its statistics.
(K_DAMPING_MAX, K_SIGMA_DAMPING, K_COND_SLOWDOWN, K_COND_STOP, K_LENGTH, K_ITERATIONS,
 K_MAX_ERROR_M, K_MAX_ERROR_RAD, K_NULLSPACE_GAIN, K_FOLLOW) = range(10)
N_DRAG_PARAMS = 10
S_SCALE, S_COND, S_SIGMA_MIN, S_DAMPING, S_ERROR_M = range(5)
N_STATS = 5


@jit
def rotvec_of(r: F64, out: F64) -> None:
    """``out`` (3,) = the rotation vector of ``r`` (3, 3), as
    :func:`hgcli.frames.rotvec_from_matrix`."""
    cos = min(max((r[0, 0] + r[1, 1] + r[2, 2] - 1.0) * 0.5, -1.0), 1.0)
    angle = math.acos(cos)
    wx, wy, wz = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    if angle < 1e-7:
        out[0], out[1], out[2] = 0.5 * wx, 0.5 * wy, 0.5 * wz
    elif angle > math.pi - 1e-4:
        # Near π the skew part vanishes: the axis from the symmetric part.
        k = 0
        for i in range(1, 3):
            if r[i, i] > r[k, k]:
                k = i
        for i in range(3):
            out[i] = (r[i, k] + r[k, i]) * 0.5
        out[k] = math.sqrt(max((r[k, k] + 1.0) * 0.5, 0.0))
        norm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
        for i in range(3):
            out[i] = out[i] / norm * angle
    else:
        f = angle / (2.0 * math.sin(angle))
        out[0], out[1], out[2] = wx * f, wy * f, wz * f


@jit
def rotate_by(v: F64, r: F64, out: F64) -> None:
    """``out`` (3, 3) = Rodrigues(``v`` (3,)) @ ``r`` (3, 3) (out may not alias r)."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-12:
        for i in range(3):
            for j in range(3):
                out[i, j] = r[i, j]
        return
    kx, ky, kz = v[0] / angle, v[1] / angle, v[2] / angle
    s, c = math.sin(angle), 1.0 - math.cos(angle)
    # I + sin K + (1 - cos) K², K the cross-product matrix of the unit axis
    m = np.empty((3, 3))
    m[0, 0] = 1.0 - c * (ky * ky + kz * kz)
    m[1, 1] = 1.0 - c * (kx * kx + kz * kz)
    m[2, 2] = 1.0 - c * (kx * kx + ky * ky)
    m[0, 1] = -s * kz + c * kx * ky
    m[1, 0] = s * kz + c * kx * ky
    m[0, 2] = s * ky + c * kx * kz
    m[2, 0] = -s * ky + c * kx * kz
    m[1, 2] = -s * kx + c * ky * kz
    m[2, 1] = s * kx + c * ky * kz
    for i in range(3):
        for j in range(3):
            out[i, j] = m[i, 0] * r[0, j] + m[i, 1] * r[1, j] + m[i, 2] * r[2, j]


@jit
def _relative_rotvec(a: F64, b: F64, out: F64) -> None:
    """``out`` (3,) = the rotation vector of ``a @ b.T`` (both (3, 3))."""
    m = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            m[i, j] = a[i, 0] * b[j, 0] + a[i, 1] * b[j, 1] + a[i, 2] * b[j, 2]
    rotvec_of(m, out)


@jit
def pose_jacobian_into(q: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                       segment: int, offset: F64, point: F64, active: NDArray[np.bool_],
                       seg: F64, joint: F64, motion: F64, jorigin: F64, jdir: F64,
                       p: F64, r: F64, jac: F64) -> None:
    """Grasped point ``p`` (3,), link rotation ``r`` (3, 3) and Jacobian ``jac`` (6, n) at
    ``q`` (n,), as :meth:`hgcli.guidance.ee_drag.EeDrag.pose_jacobian`; also fills the
    frames the speed budget needs: ``seg`` (n + 1, 4, 4) segment2base, ``jorigin`` and
    ``jdir`` (n, 3) the joint axes in the base frame (``joint`` (n, 4, 4), ``motion``
    (4, 4) scratch)."""
    n = q.shape[0]
    chain_frames(q, origins, axes, prismatic, seg, joint, motion)
    for k in range(n):
        for c in range(3):
            jorigin[k, c] = joint[k, c, 3]
            jdir[k, c] = (joint[k, c, 0] * axes[k, 0] + joint[k, c, 1] * axes[k, 1]
                          + joint[k, c, 2] * axes[k, 2])
    f = seg[segment]
    for i in range(3):
        for j in range(3):
            r[i, j] = f[i, 0] * offset[0, j] + f[i, 1] * offset[1, j] + f[i, 2] * offset[2, j]
    for i in range(3):
        t = f[i, 0] * offset[0, 3] + f[i, 1] * offset[1, 3] + f[i, 2] * offset[2, 3] + f[i, 3]
        p[i] = r[i, 0] * point[0] + r[i, 1] * point[1] + r[i, 2] * point[2] + t
    for k in range(n):
        ax, ay, az = jdir[k, 0], jdir[k, 1], jdir[k, 2]
        if not active[k]:
            for c in range(6):
                jac[c, k] = 0.0
        elif prismatic[k]:
            jac[0, k], jac[1, k], jac[2, k] = ax, ay, az
            jac[3, k], jac[4, k], jac[5, k] = 0.0, 0.0, 0.0
        else:
            lx = p[0] - jorigin[k, 0]
            ly = p[1] - jorigin[k, 1]
            lz = p[2] - jorigin[k, 2]
            jac[0, k] = ay * lz - az * ly
            jac[1, k] = az * lx - ax * lz
            jac[2, k] = ax * ly - ay * lx
            jac[3, k], jac[4, k], jac[5, k] = ax, ay, az


@jit
def svd_rows3(j: F64) -> tuple[F64, F64, F64]:
    """Thin SVD of a 3-row matrix ``j`` (3, n): ``u`` (3, k), ``s`` (k,) descending and
    ``vt`` (k, n), k = min(3, n), as ``np.linalg.svd(j, full_matrices=False)`` (up to the
    signs of singular vector pairs, and any basis of a repeated singular value's space).

    One-sided Jacobi (Hestenes) on the three columns of ``jᵀ`` (n, 3): plane rotations make
    them orthogonal, their norms are the singular values, the rotations' product the left
    singular vectors. For a few columns this is a handful of short loops, where LAPACK's
    call costs about 5 µs; its singular values are accurate relative to each, not only to
    the largest.
    """
    n = j.shape[1]
    a = np.empty((n, 3))
    for k in range(n):
        for c in range(3):
            a[k, c] = j[c, k]
    v = np.eye(3)
    for _ in range(60):
        rotated = False
        for p in range(2):
            for q in range(p + 1, 3):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for k in range(n):
                    alpha += a[k, p] * a[k, p]
                    beta += a[k, q] * a[k, q]
                    gamma += a[k, p] * a[k, q]
                if abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                # The rotation that makes columns p and q orthogonal (the smaller angle).
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.hypot(1.0, zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for k in range(n):
                    x, y = a[k, p], a[k, q]
                    a[k, p] = cs * x - sn * y
                    a[k, q] = sn * x + cs * y
                for k in range(3):
                    x, y = v[k, p], v[k, q]
                    v[k, p] = cs * x - sn * y
                    v[k, q] = sn * x + cs * y
        if not rotated:
            break
    norms = np.empty(3)
    for c in range(3):
        acc = 0.0
        for k in range(n):
            acc += a[k, c] * a[k, c]
        norms[c] = math.sqrt(acc)
    # Descending order of three (np.argsort would add a second to the compile).
    order = np.array([0, 1, 2])
    for i in range(2):
        for k in range(2 - i):
            if norms[order[k]] < norms[order[k + 1]]:
                order[k], order[k + 1] = order[k + 1], order[k]
    m = min(3, n)
    u = np.empty((3, m))
    s = np.empty(m)
    vt = np.zeros((m, n))
    for i in range(m):
        c = order[i]
        s[i] = norms[c]
        for k in range(3):
            u[k, i] = v[k, c]
        if norms[c] > 0.0:
            for k in range(n):
                vt[i, k] = a[k, c] / norms[c]
    return u, s, vt


@jit
def _dls(j: F64, e: F64, damping_max: float, sigma_damping: float,
         dq: F64) -> tuple[float, float, float, F64, int]:
    """Damped least squares for ``j`` (m, n), ``e`` (m,) into ``dq`` (n,): λ, κ, σ_min, the
    right singular vectors (m, n) and the numerical rank (EeDrag._dls); m = 3."""
    u, s, vt = svd_rows3(j)
    m = s.shape[0]
    smin, smax = s[m - 1], s[0]
    cond = smax / smin if smin > 1e-12 else np.inf
    lam2 = damping_max ** 2 * (1.0 - (smin / sigma_damping) ** 2) if smin < sigma_damping \
        else 0.0
    for k in range(dq.shape[0]):
        dq[k] = 0.0
    rank = 0
    for a in range(m):
        if s[a] > 1e-9 * max(smax, 1e-12):
            rank += 1
        denom = s[a] * s[a] + lam2
        if denom > 1e-24:
            ue = 0.0
            for i in range(e.shape[0]):
                ue += u[i, a] * e[i]
            coeff = s[a] / denom * ue
            for k in range(dq.shape[0]):
                dq[k] += vt[a, k] * coeff
    return math.sqrt(lam2), cond, smin, vt, rank


@jit
def _condition(j: F64) -> float:
    """κ of ``j`` (3, n) (inf when its smallest singular value is below 1e-12)."""
    s = svd_rows3(j)[1]
    return s[0] / s[s.shape[0] - 1] if s[s.shape[0] - 1] > 1e-12 else np.inf


@jit
def _toward_singularity(q: F64, dq: F64, cond: float, mask: F64, origins: F64, axes: F64,
                        prismatic: NDArray[np.bool_], segment: int, offset: F64,
                        point: F64, active: NDArray[np.bool_]) -> bool:
    """Whether the step ``dq`` (n,) raises the position Jacobian's κ: κ after a small
    step (at most 0.01 rad) its way against ``cond`` (EeDrag._toward_singularity)."""
    n = q.shape[0]
    step = 0.0
    for k in range(n):
        step = max(step, abs(dq[k]))
    if step < 1e-12:
        return False
    f = min(1.0, 0.01 / step)
    probe = np.empty(n)
    for k in range(n):
        probe[k] = q[k] + dq[k] * f
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    jorigin = np.empty((n, 3))
    jdir = np.empty((n, 3))
    p = np.empty(3)
    r = np.empty((3, 3))
    jac = np.empty((6, n))
    pose_jacobian_into(probe, origins, axes, prismatic, segment, offset, point, active, seg,
                       joint, np.empty((4, 4)), jorigin, jdir, p, r, jac)
    jp = np.empty((3, n))
    for i in range(3):
        for k in range(n):
            jp[i, k] = jac[i, k] * mask[k]
    return bool(_condition(jp) > cond)


@jit
def _two_tasks(jac: F64, e_p: F64, e_o: F64, has_rot: bool, frozen: NDArray[np.bool_],
               q: F64, budget: float, seg: F64, jorigin: F64, jdir: F64, par: F64,
               origins: F64, axes: F64, prismatic: NDArray[np.bool_], segment: int,
               offset: F64, point: F64, active: NDArray[np.bool_], speed_pts: F64,
               speed_seg: I64, want_toward: bool, dq: F64) -> tuple[float, float, float, bool]:
    """Position task, then orientation (if ``has_rot``) in its null space within the speed
    ``budget`` (m per step; negative: none), into ``dq`` (n,): λ, κ, σ_min of the position
    task and whether its step goes toward a singularity (EeDrag._two_tasks)."""
    n = q.shape[0]
    mask = np.empty(n)
    for k in range(n):
        mask[k] = 1.0 if (active[k] and not frozen[k]) else 0.0
    jp = np.empty((3, n))
    for i in range(3):
        for k in range(n):
            jp[i, k] = jac[i, k] * mask[k]
    lam, cond, smin, vt, rank = _dls(jp, e_p, par[K_DAMPING_MAX], par[K_SIGMA_DAMPING], dq)
    toward = False
    if want_toward and cond > par[K_COND_SLOWDOWN]:
        toward = _toward_singularity(q, dq, cond, mask, origins, axes, prismatic, segment,
                                     offset, point, active)
    if has_rot:
        # Orientation through the joints the position task leaves free.
        length = par[K_LENGTH]
        jo = np.empty((3, n))
        for i in range(3):
            for k in range(n):
                jo[i, k] = jac[3 + i, k] * length * mask[k]
        jo_free = jo.copy()
        for i in range(3):
            for a in range(rank):
                c = 0.0
                for k in range(n):
                    c += jo[i, k] * vt[a, k]
                for k in range(n):
                    jo_free[i, k] -= c * vt[a, k]
        rest = np.empty(3)
        for i in range(3):
            c = 0.0
            for k in range(n):
                c += jo[i, k] * dq[k]
            rest[i] = e_o[i] - c
        d_o = np.empty(n)
        _dls(jo_free, rest, par[K_DAMPING_MAX], par[K_SIGMA_DAMPING], d_o)
        alpha = 1.0
        if budget >= 0.0:
            alpha = orientation_share(seg, jorigin, jdir, prismatic, speed_pts, speed_seg, dq,
                                      d_o, budget)
        for k in range(n):
            dq[k] += d_o[k] * alpha
    return lam, cond, smin, toward


@jit
def _nullspace(jac: F64, has_rot: bool, q: F64, frozen: NDArray[np.bool_],
               active: NDArray[np.bool_], joint_lower: F64, joint_upper: F64, span: F64,
               par: F64, out: F64) -> None:
    """``out`` (n,): a step toward the middle of the joint ranges in the null space of the
    task Jacobian (rows weighted as EeDrag's, 3 without orientation), at most
    ``nullspace_gain`` × 0.01 rad; zero when the free joints leave no null space
    (EeDrag._nullspace)."""
    n = q.shape[0]
    rows = 6 if has_rot else 3
    for k in range(n):
        out[k] = 0.0
    n_free = 0
    for k in range(n):
        if active[k] and not frozen[k]:
            n_free += 1
    gain = par[K_NULLSPACE_GAIN]
    if gain == 0.0 or n_free <= rows:
        return
    j = np.empty((rows, n))
    for i in range(rows):
        w = 1.0 if i < 3 else par[K_LENGTH]
        for k in range(n):
            j[i, k] = w * jac[i, k] if (active[k] and not frozen[k]) else 0.0
    _, s, vt = np.linalg.svd(j, full_matrices=True)
    rank = 0
    for a in range(s.shape[0]):
        if s[a] > 1e-6 * max(s[0], 1e-12):
            rank += 1
    # Zghal's joint-limit index H = Σ range² / (4 (u − q)(q − l)): 1 at mid-range,
    # unbounded at a limit, so its gradient pushes hardest on the joint nearest a limit.
    grad = np.empty(n)
    for k in range(n):
        lo = max(q[k] - joint_lower[k], 1e-6)
        hi = max(joint_upper[k] - q[k], 1e-6)
        free = 1.0 if (active[k] and not frozen[k]) else 0.0
        grad[k] = span[k] ** 2 * (hi - lo) / (4.0 * hi ** 2 * lo ** 2) * free
    for a in range(rank, n):
        c = 0.0
        for k in range(n):
            c += vt[a, k] * grad[k]
        for k in range(n):
            out[k] += vt[a, k] * c
    norm = 0.0
    for k in range(n):
        norm += out[k] * out[k]
    norm = math.sqrt(norm)
    # Self-motion never outruns the drag.
    limit = gain * 0.01
    if norm > limit:
        for k in range(n):
            out[k] *= limit / norm


@jit
def drag_step(q: F64, target_p: F64, target_r: F64, has_rot: bool, move: bool,
              delta_p: F64, gain: float, hand_r: F64, has_hand_r: bool, prev_hand_r: F64,
              has_prev: bool, budget: float, par: F64, origins: F64, axes: F64,
              prismatic: NDArray[np.bool_], segment: int, offset: F64, point: F64,
              active: NDArray[np.bool_], lower: F64, upper: F64, joint_lower: F64,
              joint_upper: F64, span: F64, speed_pts: F64, speed_seg: I64, q_out: F64,
              limited: NDArray[np.bool_], stats: F64) -> None:
    """One frame of end-effector drag, compiled: :meth:`EeDrag.drag` (``move``) or
    :meth:`EeDrag.solve` (not ``move``) in one call, the same steps in the same order.

    ``q`` (n,) the joints now; ``target_p`` (3,) and ``target_r`` (3, 3) the target, moved
    in place when ``move`` (by ``gain`` × ``delta_p`` (3,), by the hand's turn from
    ``prev_hand_r`` to ``hand_r`` (3, 3) with ``follow``, and the slip); ``has_rot``
    False: position only. ``budget`` (m per iteration, negative: none) the orientation's
    speed budget over ``speed_pts`` (P, 3) in segments ``speed_seg`` (P,). The chain:
    ``origins`` (n, 4, 4), ``axes`` (n, 3), ``prismatic`` (n,); the grasped ``point`` (3,)
    in ``offset`` (4, 4) of ``segment``; ``active`` (n,) the joints that move it;
    ``lower``/``upper`` (n,) the limits less the margin, ``joint_lower``/``joint_upper``/
    ``span`` (n,) the limits and ranges. ``par`` (N_DRAG_PARAMS,) the config. Outputs:
    ``q_out`` (n,), ``limited`` (n,), ``stats`` (N_STATS,).
    """
    n = q.shape[0]
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    jorigin = np.empty((n, 3))
    jdir = np.empty((n, 3))
    p = np.empty(3)
    r = np.empty((3, 3))
    jac = np.empty((6, n))
    v = np.empty(3)
    turned = np.empty((3, 3))
    pose_jacobian_into(q, origins, axes, prismatic, segment, offset, point, active, seg,
                       joint, motion, jorigin, jdir, p, r, jac)
    if move:
        for c in range(3):
            target_p[c] = target_p[c] + gain * delta_p[c]
        if par[K_FOLLOW] != 0.0 and has_hand_r and has_prev:
            _relative_rotvec(hand_r, prev_hand_r, v)
            for c in range(3):
                v[c] *= gain
            rotate_by(v, target_r, turned)
            target_r[:, :] = turned
        # The grasp slips rather than winding up an offset the arm cannot follow.
        dist = math.sqrt((target_p[0] - p[0]) ** 2 + (target_p[1] - p[1]) ** 2
                         + (target_p[2] - p[2]) ** 2)
        if dist > par[K_MAX_ERROR_M]:
            f = par[K_MAX_ERROR_M] / dist
            for c in range(3):
                target_p[c] = p[c] + (target_p[c] - p[c]) * f
        _relative_rotvec(target_r, r, v)
        ang = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if ang > par[K_MAX_ERROR_RAD]:
            for c in range(3):
                v[c] *= par[K_MAX_ERROR_RAD] / ang
            rotate_by(v, r, turned)
            target_r[:, :] = turned
    qa = q_out
    qa[:] = q
    limited[:] = False
    scale, cond, smin, lam, error_m = 1.0, 1.0, 1.0, 0.0, 0.0
    e_p = np.empty(3)
    e_o = np.zeros(3)
    dq = np.empty(n)
    ns = np.empty(n)
    q_new = np.empty(n)
    over = np.empty(n, np.bool_)
    for it in range(int(par[K_ITERATIONS])):
        if it > 0:
            pose_jacobian_into(qa, origins, axes, prismatic, segment, offset, point, active,
                               seg, joint, motion, jorigin, jdir, p, r, jac)
        for c in range(3):
            e_p[c] = target_p[c] - p[c]
        if it == 0:
            error_m = math.sqrt(e_p[0] * e_p[0] + e_p[1] * e_p[1] + e_p[2] * e_p[2])
        if has_rot:
            _relative_rotvec(target_r, r, e_o)
            for c in range(3):
                e_o[c] *= par[K_LENGTH]
        lam, cond, smin, toward = _two_tasks(
            jac, e_p, e_o, has_rot, limited, qa, budget, seg, jorigin, jdir, par, origins,
            axes, prismatic, segment, offset, point, active, speed_pts, speed_seg, True, dq)
        if it == 0:
            scale = singularity_scale(cond, toward, par[K_COND_SLOWDOWN], par[K_COND_STOP])
        _nullspace(jac, has_rot, qa, limited, active, joint_lower, joint_upper, span, par, ns)
        fresh = False
        for k in range(n):
            dq[k] = dq[k] * scale + ns[k] * scale
            q_new[k] = qa[k] + dq[k]
            over[k] = q_new[k] < lower[k] or q_new[k] > upper[k]
            fresh = fresh or (over[k] and not limited[k])
        if fresh:
            # Hold the joint at its limit and let the rest of the chain do the motion.
            for k in range(n):
                limited[k] = limited[k] or over[k]
            lam, cond, smin, _ = _two_tasks(
                jac, e_p, e_o, has_rot, limited, qa, budget, seg, jorigin, jdir, par,
                origins, axes, prismatic, segment, offset, point, active, speed_pts,
                speed_seg, False, dq)
            for k in range(n):
                q_new[k] = qa[k] + dq[k] * scale
        for k in range(n):
            qa[k] = min(max(q_new[k], min(lower[k], qa[k])), max(upper[k], qa[k]))
        if scale == 0.0:
            break
    stats[S_SCALE], stats[S_COND], stats[S_SIGMA_MIN] = scale, cond, smin
    stats[S_DAMPING], stats[S_ERROR_M] = lam, error_m


@jit
def singularity_scale(cond: float, toward: bool, lo: float, hi: float) -> float:
    """The slow-down (1 none, 0 stopped) for κ ``cond`` between ``lo`` and ``hi``, only
    for motion ``toward`` the singularity (EeDrag._singularity_scale)."""
    if not toward or cond <= lo:
        return 1.0
    if cond >= hi:
        return 0.0
    return (hi - cond) / (hi - lo)


def drag_params(cfg: EeDragConfig) -> F64:
    """The kernel's parameter vector (N_DRAG_PARAMS,) for a drag config."""
    par = np.zeros(N_DRAG_PARAMS)
    par[K_DAMPING_MAX], par[K_SIGMA_DAMPING] = cfg.damping_max, cfg.sigma_damping
    par[K_COND_SLOWDOWN], par[K_COND_STOP] = cfg.cond_slowdown, cfg.cond_stop
    par[K_LENGTH], par[K_ITERATIONS] = cfg.characteristic_length, cfg.iterations
    par[K_MAX_ERROR_M], par[K_MAX_ERROR_RAD] = cfg.max_error_m, cfg.max_error_rad
    par[K_NULLSPACE_GAIN] = cfg.nullspace_gain
    par[K_FOLLOW] = 1.0 if cfg.orientation == "follow" else 0.0
    return par


@jit
def grasp_pose(q: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_], segment: int,
               offset: F64, point: F64, active: NDArray[np.bool_], p: F64, r: F64) -> None:
    """The grasped point ``p`` (3,) and link rotation ``r`` (3, 3) at ``q`` (n,) (the
    chain and grasp as in :func:`drag_step`): where a drag starts."""
    n = q.shape[0]
    pose_jacobian_into(q, origins, axes, prismatic, segment, offset, point, active,
                       np.empty((n + 1, 4, 4)), np.empty((n, 4, 4)), np.empty((4, 4)),
                       np.empty((n, 3)), np.empty((n, 3)), p, r, np.empty((6, n)))
