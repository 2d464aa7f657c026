"""Compiled loops of the collision check (numba): kept apart so that importing
:mod:`hgcli.guidance.collision` (and its config) stays light.

They release the interpreter lock (``nogil``): in ``guide --realtime`` the frame worker's
check and the command loop's speed scaler then run on both cores instead of taking
turns."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
Fn = TypeVar("Fn", bound=Callable[..., Any])


def jit(fn: Fn) -> Fn:
    """numba's ``njit(cache=True, nogil=True)``, the function's type kept for mypy."""
    from numba import njit

    return cast(Fn, njit(cache=True, nogil=True)(fn))


@jit
def place(seg: F64, local: F64, segment: NDArray[np.int64], out: F64) -> None:
    """Points ``local`` (k, 3) riding on chain segments ``segment`` (k,) into the base frame."""
    for k in range(local.shape[0]):
        s = segment[k]
        x, y, z = local[k, 0], local[k, 1], local[k, 2]
        for i in range(3):
            out[k, i] = seg[s, i, 0] * x + seg[s, i, 1] * y + seg[s, i, 2] * z + seg[s, i, 3]


@jit
def field_gaps(x: F64, radii: F64, idx: NDArray[np.int64], field: NDArray[np.float32],
               origin: F64, spacing: float, pad: float, out: F64, far: float = 0.0) -> None:
    """Lower-bound gaps ``out`` (m,) of spheres ``idx`` (m,) (centres ``x``, radii) to the
    points behind a :class:`DistanceField`: the best of the eight corner bounds minus the
    distance to that corner (only the nearest corner's where that is already ``far``)."""
    nx, ny, nz = field.shape
    for m in range(idx.shape[0]):
        k = idx[m]
        u = (x[k, 0] - origin[0]) / spacing
        v = (x[k, 1] - origin[1]) / spacing
        w = (x[k, 2] - origin[2]) / spacing
        i, j, c = math.floor(u), math.floor(v), math.floor(w)
        if not (0 <= i < nx - 1 and 0 <= j < ny - 1 and 0 <= c < nz - 1):
            out[m] = pad - radii[k]
            continue
        # The nearest corner first: enough to see a sphere is far from everything.
        ri, rj, rc = round(u), round(v), round(w)
        best = field[ri, rj, rc] - math.sqrt((u - ri) ** 2 + (v - rj) ** 2
                                             + (w - rc) ** 2) * spacing
        if best - radii[k] < far:
            for di in range(2):
                for dj in range(2):
                    for dc in range(2):
                        d = math.sqrt((u - i - di) ** 2 + (v - j - dj) ** 2
                                      + (w - c - dc) ** 2) * spacing
                        best = max(best, field[i + di, j + dj, c + dc] - d)
        out[m] = best - radii[k]


@jit
def self_min(x: F64, radii: F64, cw: F64, cl_r: F64, pa: NDArray[np.int64],
             pb: NDArray[np.int64], starts: NDArray[np.int64], order: NDArray[np.int64],
             threshold: float) -> tuple[float, int, int]:
    """Smallest gap between the spheres of cluster pairs (``pa``, ``pb``); a pair whose
    bounding spheres are ``threshold`` apart or more counts with that bound. Close pairs
    are opened nearest first, and one whose bound cannot beat the best gap so far is not
    opened at all (branch and bound)."""
    count = pa.shape[0]
    coarse = np.empty(count)
    best, ba, bb = np.inf, -1, -1
    for p in range(count):
        a, b = pa[p], pb[p]
        coarse[p] = math.sqrt((cw[a, 0] - cw[b, 0]) ** 2 + (cw[a, 1] - cw[b, 1]) ** 2
                              + (cw[a, 2] - cw[b, 2]) ** 2) - cl_r[a] - cl_r[b]
        if coarse[p] >= threshold and coarse[p] < best:
            best, ba, bb = coarse[p], a, b
    for p in np.argsort(coarse):
        if coarse[p] >= threshold or coarse[p] >= best:
            break
        a, b = pa[p], pb[p]
        for ia in range(starts[a], starts[a + 1]):
            ka = order[ia]
            for ib in range(starts[b], starts[b + 1]):
                kb = order[ib]
                g = math.sqrt((x[ka, 0] - x[kb, 0]) ** 2 + (x[ka, 1] - x[kb, 1]) ** 2
                              + (x[ka, 2] - x[kb, 2]) ** 2) - radii[ka] - radii[kb]
                if g < best:
                    best, ba, bb = g, a, b
    return best, ba, bb


@jit
def env_min_clustered(x: F64, radii: F64, cw: F64, cl_r: F64, clusters: NDArray[np.int64],
                      starts: NDArray[np.int64], order: NDArray[np.int64],
                      field: NDArray[np.float32], origin: F64, spacing: float, pad: float,
                      threshold: float) -> tuple[float, int]:
    """Smallest sphere-to-environment gap: each cluster's bounding sphere first, then the
    spheres of clusters that could hold a gap below ``threshold`` and below the best so
    far, nearest first. Returns the gap and the sphere (-1 when none)."""
    m = clusters.shape[0]
    one = np.zeros(1, np.int64)
    scratch = np.empty(1)
    coarse = np.empty(m)
    no_radius = np.zeros(cw.shape[0])
    for k in range(m):
        one[0] = clusters[k]
        field_gaps(cw, no_radius, one, field, origin, spacing, pad, scratch, np.inf)
        coarse[k] = scratch[0] - cl_r[clusters[k]]
    best, where = np.inf, -1
    for k in np.argsort(coarse):
        c = clusters[k]
        if coarse[k] >= threshold:
            if coarse[k] < best:
                best, where = coarse[k], order[starts[c]]
            break
        if coarse[k] >= best:
            break
        for i in range(starts[c], starts[c + 1]):
            one[0] = order[i]
            field_gaps(x, radii, one, field, origin, spacing, pad, scratch, np.inf)
            if scratch[0] < best:
                best, where = scratch[0], order[i]
    return best, where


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
def env_min(x: F64, radii: F64, idx: NDArray[np.int64], field: NDArray[np.float32],
            origin: F64, spacing: float, pad: float, scratch: F64, far: float
            ) -> tuple[float, int]:
    """The smallest field gap over spheres ``idx`` and the sphere where it is (gaps of
    ``far`` or more are bounds only)."""
    field_gaps(x, radii, idx, field, origin, spacing, pad, scratch, far)
    best, where = np.inf, -1
    for m in range(idx.shape[0]):
        if scratch[m] < best:
            best, where = scratch[m], idx[m]
    return best, where
