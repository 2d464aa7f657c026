"""The paper's joint decomposition: a hand's displacement as rotations down the chain.

For the engaged link, starting at the joint that moves it and going toward the base (the
paper, Methodology): the hand's frame-to-frame displacement ``p0 → p1`` is projected onto
the plane through the joint's origin normal to its axis; the angle between the projected
lever vectors ``p0 - o`` and ``p1 - o`` is the joint's update. The previous hand point is
rotated by the update about the joint, and what remains of the displacement (``p1`` minus
the rotated point) passes to the next joint, until it is done or the joints run out. Any
number of revolute joints works (a 7-axis arm too); a prismatic joint takes the component
of the remaining vector along its axis.

Two documented departures from the paper:

- **Limits.** The paper keeps a joint unchanged when its update would violate a limit. We
  clamp the update at the limit and pass the rest of the displacement on to the next
  joint, so a link pushed against a limit still goes as far as it can and the other joints
  take over the remaining motion (``limit_reached`` is recorded).
- **Passes.** One sweep down the chain cannot always realise an in-plane displacement (the
  residual of the last joint is not tangent to the next one's lever); ``passes`` sweeps
  repeat it from the carried point, as cyclic coordinate descent does, and stop early
  once the remaining vector is below a micrometre. ``passes = 1`` is the paper.

All kernels are numba-compiled and work in the robot's base frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance._jit import jit
from hgcli.guidance.kinematics import chain_frames
from hgcli.robot.model import F64

DONE_M = 1e-6          # remaining displacement below this is done
MIN_LEVER_M = 1e-4     # a hand this close to a joint axis cannot turn it


@jit
def rotate_about(p: F64, o: F64, a0: float, a1: float, a2: float, angle: float) -> None:
    """Rotate point ``p`` (3,) in place about the axis through ``o`` along unit (a0, a1, a2)."""
    v0, v1, v2 = p[0] - o[0], p[1] - o[1], p[2] - o[2]
    s, c = math.sin(angle), math.cos(angle)
    dot = a0 * v0 + a1 * v1 + a2 * v2
    c0 = a1 * v2 - a2 * v1
    c1 = a2 * v0 - a0 * v2
    c2 = a0 * v1 - a1 * v0
    p[0] = o[0] + v0 * c + c0 * s + a0 * dot * (1.0 - c)
    p[1] = o[1] + v1 * c + c1 * s + a1 * dot * (1.0 - c)
    p[2] = o[2] + v2 * c + c2 * s + a2 * dot * (1.0 - c)


@jit
def decompose(q: F64, p0: F64, p1: F64, first: int, last: int, passes: int,
              origins: F64, axes: F64, prismatic: NDArray[np.bool_], lower: F64, upper: F64,
              seg: F64, joint: F64, motion: F64) -> int:
    """Move joints ``first .. last - 1`` of ``q`` (n,) so that point ``p0`` goes toward ``p1``.

    ``p0`` (3,) is the previous hand point (carried along, in place, by every update), ``p1``
    (3,) the current one, both in the base frame. Joints are swept from ``last - 1`` down
    to ``first``, ``passes`` times. Returns a bit mask of the joints that were clamped at a
    limit (bit k for joint k). ``seg``, ``joint``, ``motion`` are FK scratch buffers.
    """
    clamped = 0
    for _ in range(passes):
        rx, ry, rz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        if rx * rx + ry * ry + rz * rz < DONE_M * DONE_M:
            break
        chain_frames(q, origins, axes, prismatic, seg, joint, motion)
        for k in range(last - 1, first - 1, -1):
            rx, ry, rz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
            if rx * rx + ry * ry + rz * rz < DONE_M * DONE_M:
                break
            jf = joint[k]
            ax, ay, az = axes[k, 0], axes[k, 1], axes[k, 2]
            a0 = jf[0, 0] * ax + jf[0, 1] * ay + jf[0, 2] * az
            a1 = jf[1, 0] * ax + jf[1, 1] * ay + jf[1, 2] * az
            a2 = jf[2, 0] * ax + jf[2, 1] * ay + jf[2, 2] * az
            if prismatic[k]:
                step = rx * a0 + ry * a1 + rz * a2
            else:
                u0, u1, u2 = p0[0] - jf[0, 3], p0[1] - jf[1, 3], p0[2] - jf[2, 3]
                w0, w1, w2 = p1[0] - jf[0, 3], p1[1] - jf[1, 3], p1[2] - jf[2, 3]
                du = u0 * a0 + u1 * a1 + u2 * a2
                dw = w0 * a0 + w1 * a1 + w2 * a2
                u0, u1, u2 = u0 - du * a0, u1 - du * a1, u2 - du * a2
                w0, w1, w2 = w0 - dw * a0, w1 - dw * a1, w2 - dw * a2
                if (u0 * u0 + u1 * u1 + u2 * u2 < MIN_LEVER_M * MIN_LEVER_M
                        or w0 * w0 + w1 * w1 + w2 * w2 < MIN_LEVER_M * MIN_LEVER_M):
                    continue
                cross = (a0 * (u1 * w2 - u2 * w1) + a1 * (u2 * w0 - u0 * w2)
                         + a2 * (u0 * w1 - u1 * w0))
                step = math.atan2(cross, u0 * w0 + u1 * w1 + u2 * w2)
            new = q[k] + step
            if new > upper[k]:
                new = upper[k]
                clamped |= 1 << k
            elif new < lower[k]:
                new = lower[k]
                clamped |= 1 << k
            step = new - q[k]
            q[k] = new
            if step == 0.0:
                continue
            if prismatic[k]:
                p0[0] += step * a0
                p0[1] += step * a1
                p0[2] += step * a2
            else:
                rotate_about(p0, jf[:3, 3], a0, a1, a2, step)
    return clamped
