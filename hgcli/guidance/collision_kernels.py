"""Compiled loops of the collision check (numba): kept apart so that importing
:mod:`hgcli.guidance.collision` (and its config) stays light.

A clearance is one call (:func:`clearance_kernel`): forward kinematics, the environment
test and the self-collision test, with the link spheres placed only where a bounding
sphere could not prove a gap (one dispatch instead of five, and most spheres are never
placed). The loops keep the interpreter lock: a call takes tens of microseconds, and in
``guide --realtime`` releasing it made the calling thread queue for it again behind the
other threads' Python (frame check p99 about 0.28 ms, against 0.15 ms holding it).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64, I64
from hgcli.guidance._jit import jit


@jit
def place(seg: F64, local: F64, segment: I64, out: F64) -> None:
    """Points ``local`` (k, 3) riding on chain segments ``segment`` (k,) into the base frame."""
    for k in range(local.shape[0]):
        _place_one(seg, local, segment, k, out)


@jit
def _place_one(seg: F64, local: F64, segment: I64, k: int, out: F64) -> None:
    s = segment[k]
    x, y, z = local[k, 0], local[k, 1], local[k, 2]
    for i in range(3):
        out[k, i] = seg[s, i, 0] * x + seg[s, i, 1] * y + seg[s, i, 2] * z + seg[s, i, 3]


@jit
def field_at(field: NDArray[np.uint8], unit: float, origin: F64, spacing: float, pad: float,
             x0: float, x1: float, x2: float, far: float) -> float:
    """A lower bound of the distance from point (x0, x1, x2) to the points behind a
    :class:`~hgcli.guidance.collision.DistanceField`: the best of its cell's eight corner
    bounds minus the distance to that corner, or only the nearest corner's when that is
    already ``far`` or more (the others could only raise it). ``pad`` outside the grid.
    The field holds its bounds in steps of ``unit`` (m), rounded down."""
    nx, ny, nz = field.shape
    u = (x0 - origin[0]) / spacing
    v = (x1 - origin[1]) / spacing
    w = (x2 - origin[2]) / spacing
    i, j, c = math.floor(u), math.floor(v), math.floor(w)
    if not (0 <= i < nx - 1 and 0 <= j < ny - 1 and 0 <= c < nz - 1):
        return pad
    ri, rj, rc = round(u), round(v), round(w)
    best = field[ri, rj, rc] * unit - math.sqrt((u - ri) ** 2 + (v - rj) ** 2
                                         + (w - rc) ** 2) * spacing
    if best < far:
        for di in range(2):
            for dj in range(2):
                for dc in range(2):
                    d = math.sqrt((u - i - di) ** 2 + (v - j - dj) ** 2
                                  + (w - c - dc) ** 2) * spacing
                    best = max(best, field[i + di, j + dj, c + dc] * unit - d)
    return float(best)


@jit
def field_gaps(x: F64, radii: F64, idx: I64, field: NDArray[np.uint8], unit: float,
               origin: F64, spacing: float, pad: float, out: F64, far: float = 0.0) -> None:
    """Lower-bound gaps ``out`` (m,) of spheres ``idx`` (m,) (centres ``x`` (k, 3), radii
    (k,)) to the points behind a field (see :func:`field_at`; ``far`` applies to the gap)."""
    for m in range(idx.shape[0]):
        k = idx[m]
        out[m] = field_at(field, unit, origin, spacing, pad, x[k, 0], x[k, 1], x[k, 2],
                          far + radii[k]) - radii[k]


@jit
def segments(q: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_], out: F64) -> None:
    """segment2base (n + 1, 4, 4) into ``out`` for joint values ``q`` (n,): each joint's
    origin (n, 4, 4) then its motion about / along its axis (n, 3)."""
    n = q.shape[0]
    for i in range(4):
        for j in range(4):
            out[0, i, j] = 1.0 if i == j else 0.0
    m = np.empty((4, 4))
    tmp = np.empty((4, 4))
    for k in range(n):
        x, y, z = axes[k, 0], axes[k, 1], axes[k, 2]
        for i in range(4):
            for j in range(4):
                m[i, j] = 1.0 if i == j else 0.0
        if prismatic[k]:
            m[0, 3], m[1, 3], m[2, 3] = x * q[k], y * q[k], z * q[k]
        else:
            s, c = math.sin(q[k]), math.cos(q[k])
            t = 1.0 - c
            m[0, 0], m[0, 1], m[0, 2] = c + x * x * t, x * y * t - z * s, x * z * t + y * s
            m[1, 0], m[1, 1], m[1, 2] = y * x * t + z * s, c + y * y * t, y * z * t - x * s
            m[2, 0], m[2, 1], m[2, 2] = z * x * t - y * s, z * y * t + x * s, c + z * z * t
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for h in range(4):
                    acc += origins[k, i, h] * m[h, j]
                tmp[i, j] = acc
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for h in range(4):
                    acc += out[k, i, h] * tmp[h, j]
                out[k + 1, i, j] = acc


@jit
def _dist(a: F64, i: int, b: F64, k: int) -> float:
    return math.sqrt((a[i, 0] - b[k, 0]) ** 2 + (a[i, 1] - b[k, 1]) ** 2
                     + (a[i, 2] - b[k, 2]) ** 2)


@jit
def _place_sub(seg: F64, sub_c: F64, sub_seg: I64, u: int, xs: F64, stamp: I64) -> None:
    """Sub-cluster ``u``'s centre into ``xs``, once per call (``stamp`` bit 1)."""
    if stamp[u] & 1 == 0:
        _place_one(seg, sub_c, sub_seg, u, xs)
        stamp[u] |= 1


@jit
def _place_spheres(seg: F64, centers: F64, sph_seg: I64, sub_start: I64, u: int, x: F64,
                   stamp: I64) -> None:
    """The spheres of sub-cluster ``u`` into ``x``, once per call (``stamp`` bit 2)."""
    if stamp[u] & 2 == 0:
        for k in range(sub_start[u], sub_start[u + 1]):
            _place_one(seg, centers, sph_seg, k, x)
        stamp[u] |= 2


@jit
def _nearest_first(coarse: F64, threshold: float) -> I64:
    """Indices of ``coarse`` below ``threshold`` in increasing order, then the index of
    the smallest at or above it (if any): sorting only the few close ones (a full sort of
    the ~900 cluster pairs cost more than the rest of the check)."""
    count = 0
    far, far_k = np.inf, -1
    for k in range(coarse.shape[0]):
        if coarse[k] < threshold:
            count += 1
        elif coarse[k] < far:
            far, far_k = coarse[k], k
    close = np.empty(count, np.int64)
    count = 0
    for k in range(coarse.shape[0]):
        if coarse[k] < threshold:
            close[count] = k
            count += 1
    close = close[np.argsort(coarse[close])]
    if far_k < 0:
        return close
    out = np.empty(close.shape[0] + 1, np.int64)
    out[:-1] = close
    out[-1] = far_k
    return out


@jit
def clearance_kernel(q: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_], seg: F64,
                     centers: F64, radii: F64, sph_seg: I64,
                     sub_c: F64, sub_r: F64, sub_seg: I64, sub_start: I64,
                     big_c: F64, big_r: F64, big_seg: I64, big_start: I64,
                     env_big: I64, pa: I64, pb: I64, pair_group: I64, group_best: F64,
                     field: NDArray[np.uint8], unit: float, origin: F64, spacing: float,
                     pad: float, threshold: float, x: F64, xs: F64, xb: F64, stamp: I64
                     ) -> tuple[float, int, float, int, int]:
    """The smallest sphere-to-environment gap and the smallest gap between the spheres of
    the link pairs, at joint values ``q`` (n,).

    Spheres (S) are stored sorted by sub-cluster, sub-clusters (U) by cluster (C):
    ``sub_start`` (U + 1) and ``big_start`` (C + 1) are the ranges; all centres are in their
    segment's frame. ``env_big`` lists the clusters checked against the environment,
    ``pa``/``pb`` the cluster pairs checked against each other, ``pair_group`` each
    pair's group (the link pairs that the same joints move against each other), whose
    smallest gap goes into ``group_best`` (G,). A level is opened only where its bounding
    sphere's gap is below both ``threshold`` and the best gap so far (of the environment,
    or of the pair's group; clusters nearest first), so a gap at or above ``threshold``
    is a bound only. ``x`` (S, 3), ``xs`` (U, 3), ``xb`` (C, 3), ``stamp`` (U,) are
    scratch. Returns (environment gap, its sphere, self gap (the smallest group's), its
    two spheres); -1 where none.
    """
    segments(q, origins, axes, prismatic, seg)
    stamp[:] = 0
    place(seg, big_c, big_seg, xb)
    # -- the environment
    m = env_big.shape[0]
    coarse = np.empty(m)
    for k in range(m):
        c = env_big[k]
        coarse[k] = field_at(field, unit, origin, spacing, pad, xb[c, 0], xb[c, 1], xb[c, 2],
                             threshold + big_r[c]) - big_r[c]
    env_best, env_where = np.inf, -1
    for k in _nearest_first(coarse, threshold):
        c = env_big[k]
        if coarse[k] >= threshold or coarse[k] >= env_best:
            if coarse[k] < env_best:
                env_best, env_where = coarse[k], sub_start[big_start[c]]
            break
        for u in range(big_start[c], big_start[c + 1]):
            _place_sub(seg, sub_c, sub_seg, u, xs, stamp)
            g = field_at(field, unit, origin, spacing, pad, xs[u, 0], xs[u, 1], xs[u, 2],
                         min(env_best, threshold) + sub_r[u]) - sub_r[u]
            if g >= threshold:
                # beyond the band a bound is enough
                if g < env_best:
                    env_best, env_where = g, sub_start[u]
                continue
            if g >= env_best:
                continue
            _place_spheres(seg, centers, sph_seg, sub_start, u, x, stamp)
            for i in range(sub_start[u], sub_start[u + 1]):
                g = field_at(field, unit, origin, spacing, pad, x[i, 0], x[i, 1], x[i, 2],
                             env_best + radii[i]) - radii[i]
                if g < env_best:
                    env_best, env_where = g, i
    # -- link against link, one best gap per group
    group_best[:] = np.inf
    self_best, sa, sb = np.inf, -1, -1
    count = pa.shape[0]
    pair_coarse = np.empty(count)
    for p in range(count):
        cp = _dist(xb, pa[p], xb, pb[p]) - big_r[pa[p]] - big_r[pb[p]]
        pair_coarse[p] = cp
        grp = pair_group[p]
        if cp >= threshold and cp < group_best[grp]:
            # beyond the band a bound is enough
            group_best[grp] = cp
            if cp < self_best:
                self_best, sa, sb = (cp, sub_start[big_start[pa[p]]],
                                     sub_start[big_start[pb[p]]])
    for p in _nearest_first(pair_coarse, threshold):
        grp = pair_group[p]
        a, b = pa[p], pb[p]
        if pair_coarse[p] >= threshold or pair_coarse[p] >= group_best[grp]:
            continue
        for u in range(big_start[a], big_start[a + 1]):
            _place_sub(seg, sub_c, sub_seg, u, xs, stamp)
            gap = _dist(xs, u, xb, b) - sub_r[u] - big_r[b]
            if gap >= threshold:
                if gap < group_best[grp]:
                    group_best[grp] = gap
                    if gap < self_best:
                        self_best, sa, sb = gap, sub_start[u], sub_start[big_start[b]]
                continue
            if gap >= group_best[grp]:
                continue
            for w in range(big_start[b], big_start[b + 1]):
                _place_sub(seg, sub_c, sub_seg, w, xs, stamp)
                gap = _dist(xs, u, xs, w) - sub_r[u] - sub_r[w]
                if gap >= threshold:
                    if gap < group_best[grp]:
                        group_best[grp] = gap
                        if gap < self_best:
                            self_best, sa, sb = gap, sub_start[u], sub_start[w]
                    continue
                if gap >= group_best[grp]:
                    continue
                _place_spheres(seg, centers, sph_seg, sub_start, u, x, stamp)
                _place_spheres(seg, centers, sph_seg, sub_start, w, x, stamp)
                for i in range(sub_start[u], sub_start[u + 1]):
                    for k in range(sub_start[w], sub_start[w + 1]):
                        gap = _dist(x, i, x, k) - radii[i] - radii[k]
                        if gap < group_best[grp]:
                            group_best[grp] = gap
                            if gap < self_best:
                                self_best, sa, sb = gap, i, k
    return env_best, env_where, self_best, sa, sb


@jit
def motion_bounds(q: F64, q_prev: F64, v: F64, a: F64, lever: F64, amax: F64, jmax: F64,
                  dt: float, masks: NDArray[np.bool_], moved: F64, reach: F64) -> None:
    """Bounds (m) on how far link spheres move, for the collision speed scaler: for each
    row of ``masks`` (G, n), the motion of the joints it marks (a link pair's gap changes
    only by the joints between the two; the environment's, by all), into ``moved`` and
    ``reach`` (G,).

    ``moved``: since ``q_prev`` (n,): sum over joints of lever (n,) times |q - q_prev|
    (moving one joint at a time, a point travels at most its distance to the axis times
    the angle). ``reach``: if the robot takes one more cycle of ``dt`` s unbraked and then
    brakes within ``amax``/``jmax`` (n,), everything it can still travel: the cycle itself
    (each joint at most |v| + |a| dt + j dt²/2 fast) plus the brake from the state after
    it, each joint at most :func:`hgcli.guidance.stop.travel_bound` of that state (the
    collinear stop's travel; the command generator takes another brake only if no joint
    of it travels farther), bounded here from the speed and acceleration the joint can
    have after the cycle (the bound grows with both). ``a`` (n,) is the acceleration's
    magnitude bound (per joint)."""
    n = q.shape[0]
    # the state after one more cycle: speed and acceleration can have grown
    ramp = 0.0
    settle = 0.0
    for j in range(n):
        ramp = max(ramp, (a[j] + jmax[j] * dt) / jmax[j])
        settle = max(settle, amax[j] / jmax[j])
    slowest = 0.0
    for j in range(n):
        vj = abs(v[j]) + a[j] * dt + 0.5 * jmax[j] * dt * dt
        v1 = vj + 0.5 * (a[j] + jmax[j] * dt) * ramp
        slowest = max(slowest, v1 / amax[j])
    brake_t = ramp + 0.5 * (slowest + settle)
    for g in range(masks.shape[0]):
        mv = 0.0
        travel = 0.0
        for j in range(n):
            if not masks[g, j]:
                continue
            vj = abs(v[j]) + a[j] * dt + 0.5 * jmax[j] * dt * dt
            v1 = vj + 0.5 * (a[j] + jmax[j] * dt) * ramp
            mv += lever[j] * abs(q[j] - q_prev[j])
            travel += lever[j] * (vj * dt + v1 * brake_t)
        moved[g] = mv
        reach[g] = travel


@jit
def scaler_bounds(q: F64, v: F64, a: F64, have_a: bool, span: float, q_prev: F64,
                  v_prev: F64, lever: F64, vmax: F64, amax: F64, jmax: F64, dt: float,
                  masks: NDArray[np.bool_], moved: F64, reach: F64) -> tuple[float, bool]:
    """One controller cycle of the collision speed scaler: its acceleration bound, then
    :func:`motion_bounds` from ``q_prev`` (n,) for each row of ``masks`` (G, n) into
    ``moved`` and ``reach`` (G,), and the fastest joint's share of its speed limit.
    Without ``a`` (``have_a`` false) the acceleration is bounded from the last velocity
    ``v_prev`` ``span`` s ago (0: unknown, the limit itself). ``q_prev`` and ``v_prev``
    become ``q`` and ``v``. Returns (speed share, at rest)."""
    n = q.shape[0]
    acc = np.empty(n)
    ratio = 0.0
    rest = True
    for j in range(n):
        if have_a:
            acc[j] = abs(a[j])
        elif span > 0.0:
            # the acceleration now differs from the last cycle's mean by at most jerk x dt
            acc[j] = min(abs(v[j] - v_prev[j]) / span + jmax[j] * span, amax[j])
        else:
            acc[j] = amax[j]
        ratio = max(ratio, abs(v[j]) / vmax[j])
        rest = rest and v[j] == 0.0
    motion_bounds(q, q_prev, v, acc, lever, amax, jmax, dt, masks, moved, reach)
    q_prev[:] = q
    v_prev[:] = v
    return ratio, rest


EDT_FAR = np.float32(1e30)   # a squared distance meaning "no occupied node"


@jit
def _edt_line(f: NDArray[np.float32], n: int, out: NDArray[np.float32], v: I64,
              z: NDArray[np.float64]) -> None:
    """The squared distance transform of one sampled function ``f`` (n,): ``out[p] =
    min_q (p - q)^2 + f[q]``, by the lower envelope of parabolas (Felzenszwalb and
    Huttenlocher, 2012). Samples at or above ``EDT_FAR`` are no sites."""
    k = -1
    for q in range(n):
        fq = f[q]
        if fq >= EDT_FAR:
            continue
        while True:
            if k < 0:
                k = 0
                v[0] = q
                z[0] = -np.inf
                break
            r = v[k]
            s = ((fq + q * q) - (f[r] + r * r)) / (2.0 * (q - r))
            if s <= z[k]:
                k -= 1
                continue
            k += 1
            v[k] = q
            z[k] = s
            break
    if k < 0:
        for p in range(n):
            out[p] = EDT_FAR
        return
    z[k + 1] = np.inf
    j = 0
    for p in range(n):
        while z[j + 1] < p:
            j += 1
        d = p - v[j]
        out[p] = d * d + f[v[j]]



@jit
def _sites_line(occupied: NDArray[np.bool_], i: int, j: int, n: int,
                out: NDArray[np.float32], limit: float) -> None:
    """The first pass of :func:`squared_edt` on one row ``occupied[i, j]`` (n,): the
    squared distance to the nearest occupied node along it, by a sweep each way."""
    last = -1
    for k in range(n):
        if occupied[i, j, k]:
            last = k
        out[k] = EDT_FAR if last < 0 else np.float32((k - last) * (k - last))
    last = -1
    for k in range(n - 1, -1, -1):
        if occupied[i, j, k]:
            last = k
        if last >= 0:
            out[k] = min(out[k], np.float32((last - k) * (last - k)))
        if out[k] > limit:
            out[k] = EDT_FAR


@jit
def squared_edt(occupied: NDArray[np.bool_], limit: float) -> NDArray[np.float32]:
    """Squared Euclidean distance (in grid steps²) from every node of a 3-D grid to its
    nearest occupied node (``EDT_FAR`` with none occupied): one 1-D transform along each
    axis in turn, exact (the squared distances are integers).

    Values above ``limit`` may come out as ``EDT_FAR`` instead: one that large cannot
    lower any value at or below ``limit`` in the next pass (a parabola never dips below
    its own height), so leaving it out keeps every value at or below ``limit`` exact, and
    lines left with no value at all are skipped. Pass ``EDT_FAR`` for an exact transform
    everywhere."""
    n0, n1, n2 = occupied.shape
    d = np.empty((n0, n1, n2), np.float32)
    m = max(n0, n1, n2)
    f = np.empty(m, np.float32)
    out = np.empty(m, np.float32)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1, np.float64)
    for i in range(n0):
        for j in range(n1):
            _sites_line(occupied, i, j, n2, out, limit)
            for k in range(n2):
                d[i, j, k] = out[k]
    for i in range(n0):
        for k in range(n2):
            seen = False
            for j in range(n1):
                f[j] = d[i, j, k]
                seen = seen or f[j] < EDT_FAR
            if not seen:
                continue
            _edt_line(f, n1, out, v, z)
            for j in range(n1):
                d[i, j, k] = out[j] if out[j] <= limit else EDT_FAR
    for j in range(n1):
        for k in range(n2):
            seen = False
            for i in range(n0):
                f[i] = d[i, j, k]
                seen = seen or f[i] < EDT_FAR
            if not seen:
                continue
            _edt_line(f, n0, out, v, z)
            for i in range(n0):
                d[i, j, k] = out[i]
    return d


@jit
def bound_field(sq: NDArray[np.float32], spacing: float, slack: float, unit: float
                ) -> NDArray[np.uint8]:
    """The distance field's bytes from squared grid distances: ``sqrt(sq) * spacing -
    slack``, at least 0, rounded down to ``unit`` steps, at most 255."""
    n0, n1, n2 = sq.shape
    out = np.empty((n0, n1, n2), np.uint8)
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                b = math.sqrt(sq[i, j, k]) * spacing - slack
                u = math.floor(b / unit) if b > 0.0 else 0.0
                out[i, j, k] = 255 if u >= 255.0 else np.uint8(u)
    return out


@jit
def nearest_within(points: F64, queries: F64, radius: float, out: F64,
                   any_point: bool) -> None:
    """The distance from each query (q, 3) to its nearest point (p, 3) when that is below
    ``radius``, else ``inf``, into ``out`` (q,) (what a k-d tree's bounded nearest query
    gives); with ``any_point`` the distance to the first point found below ``radius``
    instead (enough to tell which queries have one). The points are binned in a grid of
    cells at least ``radius`` wide (at most 128 a side), so each query looks in its own
    cell and the 26 around it."""
    for i in range(queries.shape[0]):
        out[i] = np.inf
    n = points.shape[0]
    if n == 0:
        return
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a], hi[a] = points[0, a], points[0, a]
    for p in range(n):
        for a in range(3):
            lo[a] = min(lo[a], points[p, a])
            hi[a] = max(hi[a], points[p, a])
    cell = max(radius, max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 128.0, 1e-12)
    dims = np.empty(3, np.int64)
    for a in range(3):
        dims[a] = int((hi[a] - lo[a]) / cell) + 1
    start = np.zeros(dims[0] * dims[1] * dims[2] + 1, np.int64)
    cid = np.empty(n, np.int64)
    for p in range(n):
        c = 0
        for a in range(3):
            c = c * dims[a] + min(int((points[p, a] - lo[a]) / cell), dims[a] - 1)
        cid[p] = c
        start[c + 1] += 1
    for c in range(start.shape[0] - 1):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    binned = np.empty((n, 3))
    for p in range(n):
        k = fill[cid[p]]
        fill[cid[p]] += 1
        for a in range(3):
            binned[k, a] = points[p, a]
    r2 = radius * radius
    for i in range(queries.shape[0]):
        x, y, z = queries[i, 0], queries[i, 1], queries[i, 2]
        cx = math.floor((x - lo[0]) / cell)
        cy = math.floor((y - lo[1]) / cell)
        cz = math.floor((z - lo[2]) / cell)
        best = r2
        for gx in range(max(cx - 1, 0), min(cx + 2, dims[0])):
            for gy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                for gz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                    c = (gx * dims[1] + gy) * dims[2] + gz
                    for k in range(start[c], start[c + 1]):
                        d = ((binned[k, 0] - x) ** 2 + (binned[k, 1] - y) ** 2
                             + (binned[k, 2] - z) ** 2)
                        best = min(best, d)
                        if any_point and best < r2:
                            break
                    if any_point and best < r2:
                        break
                if any_point and best < r2:
                    break
            if any_point and best < r2:
                break
        if best < r2:
            out[i] = math.sqrt(best)


@jit
def _root(parent: I64, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]   # path halving
        i = parent[i]
    return i


@jit
def components(n: int, a: I64, b: I64) -> tuple[int, I64]:
    """Connected components of the graph on nodes 0..n-1 with edges ``a[e]``–``b[e]``:
    their count and each node's component (numbered by first node), by union-find."""
    parent = np.arange(n)
    for e in range(a.shape[0]):
        ra, rb = _root(parent, a[e]), _root(parent, b[e])
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    label = np.full(n, -1, np.int64)
    count = 0
    for i in range(n):
        r = _root(parent, i)
        if label[r] < 0:
            label[r] = count
            count += 1
        label[i] = label[r]
    return count, label
