"""The per-frame work of :class:`hgcli.live.web.protocol.FrameDecoder` in one compiled call.

A frame's checks (every value finite and within ``max_abs``, every quaternion of unit
length within ``tol``) and its mapping (the page's joint order to the OpenXR slots, the
WebXR-to-world axis map of each joint row) as separate numpy calls cost a few µs of
interpreter per call, tens of them per frame; on two cores shared with the guidance and the
browser that was most of the server's 100 µs budget. One loop over the frame's 207–407
floats does it all. Compiled once (``njit(cache=True)``);
:func:`hgcli.live.web.protocol.warm` pays that before the page is served.
"""

from __future__ import annotations

import numpy as np

from hgcli.arrays import F32
from hgcli.guidance._jit import jit

OK = 0
NOT_FINITE = 1
NOT_UNIT = 2


@jit
def check_and_map(values: F32, present: np.ndarray, order: np.ndarray, to_world_t: F32,
                  max_abs: float, tol: float, palm_from: np.ndarray, valid: int,
                  position: F32, orientation: F32, radius: F32, flags: np.ndarray,
                  head: np.ndarray) -> int:
    """Check ``values`` (7 viewer floats, then per present hand 25 × 8 joint floats) and,
    when good, fill the frame: ``position`` (2, 26, 3), ``orientation`` (2, 26, 4),
    ``radius`` (2, 26) in world (NaN, NaN, 0 where no hand), ``flags`` (2, 26) (``valid``
    for a present hand's joints), the palm (slot 0) from the slots ``palm_from`` (middle
    metacarpal, middle proximal) as :func:`hgcli.session.formats.joints.derive_palm`
    derives it, and the viewer pose ``head`` (7,) float64. Returns OK, NOT_FINITE or
    NOT_UNIT (the first problem found, in that priority, like the numpy checks it
    replaces); on a problem the outputs are not filled."""
    n = values.shape[0]
    for i in range(n):
        if not abs(values[i]) <= max_abs:       # NaN compares false
            return NOT_FINITE
    hn = 0.0
    for i in range(3, 7):
        hn += float(values[i]) * float(values[i])
    if abs(hn - 1.0) > tol:
        return NOT_UNIT
    hands = (n - 7) // 200
    for k in range(hands):
        for j in range(25):
            o = 7 + 200 * k + 8 * j
            qn = 0.0
            for i in range(3, 7):
                qn += float(values[o + i]) * float(values[o + i])
            if not abs(qn - 1.0) <= tol:
                return NOT_UNIT
    position[:] = np.nan
    orientation[:] = np.nan
    radius[:] = 0.0
    flags[:] = 0
    row = np.empty(8, np.float32)
    for k in range(hands):
        h = present[k]
        for j in range(25):
            o = 7 + 200 * k + 8 * j
            for c in range(8):
                acc = np.float32(0.0)
                for i in range(8):
                    acc += values[o + i] * to_world_t[i, c]
                row[c] = acc
            slot = order[j]
            position[h, slot, :] = row[:3]
            orientation[h, slot, :] = row[3:7]
            radius[h, slot] = row[7]
            flags[h, slot] = valid
        a, b = palm_from[0], palm_from[1]
        for c in range(3):
            position[h, 0, c] = np.float32(0.5) * (position[h, a, c] + position[h, b, c])
        orientation[h, 0, :] = orientation[h, a, :]
        radius[h, 0] = radius[h, a]
        flags[h, 0] = flags[h, a] & flags[h, b]
    for c in range(7):
        acc = np.float32(0.0)
        for i in range(7):
            acc += values[i] * to_world_t[i, c]
        head[c] = acc
    return OK

