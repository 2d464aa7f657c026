"""When a hand holds a link: gating, touch and pinch engagement, and the two-hands rule.

Per hand and frame (numba kernels over caller-owned state, see :mod:`hgcli.guidance.solver`):

1. **Gate.** The control point (palm, index tip, or the pinch point midway between thumb
   and index tips) is valid when every joint it needs has OpenXR's position-valid bit and
   finite coordinates. An invalid hand is released (``tracking_lost``). A jump between
   consecutive frames faster than ``glitch_speed_m_s`` is a ``glitch``: the hand is
   released and its filter restarts at the new place. A hand that comes back after a gap
   restarts its filter too. So a hand that returns somewhere else never drags the robot.
2. **Filter.** One Euro filter, then the dead band (:mod:`hgcli.guidance.filters`).
3. **Engage.** ``touch``: the point is inside a zone (the most distal one wins).
   ``pinch``: inside a zone and pinching (thumb–index tip distance below ``pinch_on_m``;
   the pinch lasts until it exceeds ``pinch_off_m``). Either way the filtered point must
   have **settled** (moving slower than ``engage_speed_m_s``): a hand that sweeps into a
   zone on its way to the surface does not drag the link on the way in (near a joint
   axis, a short approach is a large angle). The frame a hand engages makes no motion
   (the paper: motion is the displacement from the previous frame).
4. **Hold and release.** ``touch``: a hand stays engaged while its point is inside its
   link's zone grown by ``release_margin_m``; ``pinch``: while it pinches (wherever it
   goes, so a gain far from 1 does not pull the hand out of its grip). In both, a frame
   faster than ``release_speed_m_s`` is a hand pulling away: it releases before moving
   anything (the robot could not follow it anyway: that is above the speed limit).

**Two hands.** Each hand on its own link: the hand on the more proximal link moves the
joints up to its link (0 … s_a - 1); the other hand moves only the joints between the two
links (s_a … s_b - 1), so a hand that holds a link, even still, pins every joint that
would move it, and the distal hand's previous point is first carried along by the proximal
hand's update. Both hands on one link: ``two_hands = "first"`` lets the hand that engaged
first drive and ignores the other; ``"average"`` moves the link by the mean of both hands'
displacements, from the mean of their previous points.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance._jit import jit
from hgcli.guidance.filters import dead_band_step, is_glitch, one_euro_step
from hgcli.robot.model import F64
from hgcli.session.model import INDEX_TIP, PALM, POSITION_VALID, THUMB_TIP

# Control points and engagement modes as the kernels see them.
CP_PALM, CP_INDEX, CP_PINCH = 0, 1, 2
ENGAGE_TOUCH, ENGAGE_PINCH = 0, 1

# Hand state: float columns (per hand) ...
HF_XHAT, HF_DXHAT, HF_RAW, HF_POINT, HF_PREV, HF_GRASP, HF_SPEED = 0, 3, 6, 9, 12, 15, 18
HF_LOST = 19   # (3,) where a hand holding a link was when tracking lost it
HF_SIZE = 22
# ... and integer columns.
HI_FILTER, HI_LAST_T, HI_LINK, HI_PINCH, HI_SEQ, HI_PREV_VALID = 0, 1, 2, 3, 4, 5
HI_LOST_LINK, HI_LOST_T = 6, 7   # the zone it held then (-1: none) and when (ns)
HI_SIZE = 8

# Gate outcomes.
GATE_OK, GATE_INVALID, GATE_GLITCH, GATE_RESTART = 0, 1, 2, 3


@jit
def _joint_valid(pos: NDArray[np.float32], flags: NDArray[np.uint8], j: int) -> bool:
    if (flags[j] & POSITION_VALID) == 0:
        return False
    return bool(np.isfinite(pos[j, 0]) and np.isfinite(pos[j, 1]) and np.isfinite(pos[j, 2]))


@jit
def control_point(pos: NDArray[np.float32], flags: NDArray[np.uint8], cp: int,
                  world2base: F64, out: F64) -> bool:
    """The hand's control point in the base frame into ``out`` (3,); False if not valid.

    ``pos`` (26, 3) world, ``flags`` (26,) of one hand in one frame.
    """
    if cp == CP_PALM:
        if not _joint_valid(pos, flags, PALM):
            return False
        x, y, z = float(pos[PALM, 0]), float(pos[PALM, 1]), float(pos[PALM, 2])
    elif cp == CP_INDEX:
        if not _joint_valid(pos, flags, INDEX_TIP):
            return False
        x, y, z = float(pos[INDEX_TIP, 0]), float(pos[INDEX_TIP, 1]), float(pos[INDEX_TIP, 2])
    else:
        if not (_joint_valid(pos, flags, THUMB_TIP) and _joint_valid(pos, flags, INDEX_TIP)):
            return False
        x = 0.5 * (float(pos[THUMB_TIP, 0]) + float(pos[INDEX_TIP, 0]))
        y = 0.5 * (float(pos[THUMB_TIP, 1]) + float(pos[INDEX_TIP, 1]))
        z = 0.5 * (float(pos[THUMB_TIP, 2]) + float(pos[INDEX_TIP, 2]))
    for i in range(3):
        out[i] = world2base[i, 0] * x + world2base[i, 1] * y + world2base[i, 2] * z \
            + world2base[i, 3]
    return True


@jit
def pinch_distance(pos: NDArray[np.float32], flags: NDArray[np.uint8]) -> float:
    """Thumb tip to index tip distance of one hand (m), or NaN when either is not valid."""
    if not (_joint_valid(pos, flags, THUMB_TIP) and _joint_valid(pos, flags, INDEX_TIP)):
        return math.nan
    d = 0.0
    for i in range(3):
        e = float(pos[THUMB_TIP, i]) - float(pos[INDEX_TIP, i])
        d += e * e
    return math.sqrt(d)


@jit
def gate_hand(t_ns: int, pos: NDArray[np.float32], flags: NDArray[np.uint8], hf: F64,
              hi: NDArray[np.int64], world2base: F64, cp: int, glitch_speed: float,
              min_cutoff: float, beta: float, d_cutoff: float, dead_band: float,
              pinch_on: float, pinch_off: float, raw: F64) -> int:
    """Gate, filter and dead-band one hand's control point; returns a GATE_* outcome.

    ``hf`` (HF_SIZE,) and ``hi`` (HI_SIZE,) are the hand's state rows (HF_*, HI_*); on
    GATE_OK and GATE_RESTART ``hf[HF_POINT:HF_POINT + 3]`` is the new filtered point.
    ``raw`` (3,) scratch.
    """
    d = pinch_distance(pos, flags)
    if not math.isfinite(d):
        hi[HI_PINCH] = 0
    elif hi[HI_PINCH] == 1:
        hi[HI_PINCH] = 1 if d < pinch_off else 0
    else:
        hi[HI_PINCH] = 1 if d < pinch_on else 0
    if not control_point(pos, flags, cp, world2base, raw):
        hi[HI_FILTER] = 0
        hi[HI_PREV_VALID] = 0
        hi[HI_PINCH] = 0
        return GATE_INVALID
    outcome = GATE_OK
    dt = (t_ns - hi[HI_LAST_T]) * 1e-9
    if hi[HI_PREV_VALID] == 0 or hi[HI_FILTER] == 0 or dt <= 0.0:
        outcome = GATE_RESTART
    elif is_glitch(hf[HF_RAW:HF_RAW + 3], raw, dt, glitch_speed):
        outcome = GATE_GLITCH
    hi[HI_LAST_T] = t_ns
    hi[HI_PREV_VALID] = 1
    if outcome != GATE_OK:
        for i in range(3):
            hf[HF_RAW + i] = raw[i]
            hf[HF_XHAT + i] = raw[i]
            hf[HF_DXHAT + i] = 0.0
            hf[HF_POINT + i] = raw[i]
        hi[HI_FILTER] = 1
        hf[HF_SPEED] = math.inf   # a fresh start is not a settled hand
        return outcome
    one_euro_step(hf[HF_XHAT:HF_XHAT + 3], hf[HF_DXHAT:HF_DXHAT + 3], hf[HF_RAW:HF_RAW + 3],
                  raw, dt, min_cutoff, beta, d_cutoff)
    for i in range(3):
        hf[HF_RAW + i] = raw[i]
    x0, x1, x2 = hf[HF_POINT], hf[HF_POINT + 1], hf[HF_POINT + 2]
    dead_band_step(hf[HF_POINT:HF_POINT + 3], hf[HF_XHAT:HF_XHAT + 3], dead_band)
    x0, x1, x2 = hf[HF_POINT] - x0, hf[HF_POINT + 1] - x1, hf[HF_POINT + 2] - x2
    hf[HF_SPEED] = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) / dt
    return GATE_OK


@jit
def motion_order(link0: int, link1: int, zsegment: NDArray[np.int64], seq0: int,
                 seq1: int) -> tuple[int, int]:
    """Which hand moves first (the more proximal link; on one link, the earlier grip)."""
    if link0 < 0:
        return 1, 0
    if link1 < 0:
        return 0, 1
    s0, s1 = zsegment[link0], zsegment[link1]
    if s0 < s1 or (s0 == s1 and seq0 <= seq1):
        return 0, 1
    return 1, 0
