"""Compiled forward kinematics of a serial chain, for every guidance kernel.

:func:`chain_frames` fills caller buffers with each chain segment's pose in the base frame
(numba-compiled, no allocation), from the chain's joint origins, axes and types as
:class:`~hgcli.robot.model.RobotModel` holds them. The solver, the decomposition, the
end-effector drag and the speed checks all use it, so they agree on where every link is.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance._jit import jit
from hgcli.robot.model import F64


@jit
def matmul4(a: F64, b: F64, out: F64) -> None:
    """out = a @ b for 4x4 rigid transforms (out may not alias a or b)."""
    for i in range(3):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
        out[i, 3] += a[i, 3]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@jit
def chain_frames(q: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
                 seg: F64, joint: F64, motion: F64) -> None:
    """Forward kinematics into caller buffers.

    ``q`` (n,), ``origins`` (n, 4, 4) joint origins, ``axes`` (n, 3), ``prismatic`` (n,);
    fills ``seg`` (n + 1, 4, 4) segment2base and ``joint`` (n, 4, 4) joint2base (each joint's
    frame before its motion); ``motion`` (4, 4) is scratch.
    """
    n = q.shape[0]
    for i in range(4):
        for j in range(4):
            seg[0, i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        matmul4(seg[k], origins[k], joint[k])
        x, y, z = axes[k, 0], axes[k, 1], axes[k, 2]
        if prismatic[k]:
            for i in range(4):
                for j in range(4):
                    motion[i, j] = 1.0 if i == j else 0.0
            motion[0, 3] = x * q[k]
            motion[1, 3] = y * q[k]
            motion[2, 3] = z * q[k]
        else:
            s, c = math.sin(q[k]), math.cos(q[k])
            t = 1.0 - c
            motion[0, 0] = c + x * x * t
            motion[0, 1] = x * y * t - z * s
            motion[0, 2] = x * z * t + y * s
            motion[1, 0] = y * x * t + z * s
            motion[1, 1] = c + y * y * t
            motion[1, 2] = y * z * t - x * s
            motion[2, 0] = z * x * t - y * s
            motion[2, 1] = z * y * t + x * s
            motion[2, 2] = c + z * z * t
            motion[0, 3] = 0.0
            motion[1, 3] = 0.0
            motion[2, 3] = 0.0
            motion[3, 0] = 0.0
            motion[3, 1] = 0.0
            motion[3, 2] = 0.0
            motion[3, 3] = 1.0
        matmul4(joint[k], motion, seg[k + 1])
