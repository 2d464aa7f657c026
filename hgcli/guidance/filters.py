"""Hand-position filters: the One Euro filter, a dead band, and a glitch test.

These are numba-compiled kernels on 3-vectors, called by the per-frame solver; they work on
caller-owned state arrays so that a whole session runs without a Python call per frame.

- **One Euro filter** (Casiez, Roussel, Vogel, CHI 2012): an exponential low-pass whose
  cutoff rises with the (low-passed) speed, ``fc = min_cutoff + beta * |dx|``; with
  ``alpha(fc, dt) = 1 / (1 + 1 / (2 pi fc dt))``. Slow hands are smoothed hard (jitter goes),
  fast purposeful motion passes with little lag. For a 3-D point the speed is the norm of
  the velocity estimate and one cutoff serves all three axes (the point is not distorted).
  The speed is estimated from consecutive raw samples, as the authors' reference code
  does (from the previous *output* a ramp's lag would read as speed).
- **Dead band**: the output stays at an anchor until the hand is more than ``width`` away,
  then the anchor is dragged along at that distance: tremor below the width never moves
  the robot, and purposeful motion is passed on in full (minus one width at reversals).
- **Glitch**: a jump between consecutive frames faster than a hand moves.
"""

from __future__ import annotations

import math

import numpy as np

from hgcli.guidance._jit import jit
from hgcli.robot.model import F64


@jit
def smoothing_alpha(cutoff_hz: float, dt: float) -> float:
    """The exponential smoothing factor of a first-order low-pass at ``cutoff_hz``."""
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * cutoff_hz * dt))


@jit
def one_euro_step(x_hat: F64, dx_hat: F64, x_prev: F64, x: F64, dt: float,
                  min_cutoff: float, beta: float, d_cutoff: float) -> None:
    """Advance a One Euro filter by one sample ``x`` (3,), ``dt`` s after ``x_prev`` (3,).

    ``x_hat`` (3,) (previous output, updated in place to the new one) and ``dx_hat`` (3,)
    (low-passed velocity, updated in place).
    """
    a_d = smoothing_alpha(d_cutoff, dt)
    speed2 = 0.0
    for i in range(3):
        dx = (x[i] - x_prev[i]) / dt
        dx_hat[i] += a_d * (dx - dx_hat[i])
        speed2 += dx_hat[i] * dx_hat[i]
    a = smoothing_alpha(min_cutoff + beta * math.sqrt(speed2), dt)
    for i in range(3):
        x_hat[i] += a * (x[i] - x_hat[i])


@jit
def dead_band_step(anchor: F64, x: F64, width: float) -> None:
    """Drag ``anchor`` (3,) toward ``x`` (3,) so that it stays within ``width`` of it."""
    d0, d1, d2 = x[0] - anchor[0], x[1] - anchor[1], x[2] - anchor[2]
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if dist > width:
        k = (dist - width) / dist
        anchor[0] += k * d0
        anchor[1] += k * d1
        anchor[2] += k * d2


@jit
def is_glitch(previous: F64, current: F64, dt: float, max_speed: float) -> bool:
    """True when moving from ``previous`` to ``current`` (3,) in ``dt`` s is too fast."""
    d0 = current[0] - previous[0]
    d1 = current[1] - previous[1]
    d2 = current[2] - previous[2]
    return bool(d0 * d0 + d1 * d1 + d2 * d2 > (max_speed * dt) ** 2)


def one_euro(t_s: F64, x: F64, min_cutoff: float, beta: float, d_cutoff: float) -> F64:
    """Filter a whole signal: times (N,) s, samples (N, 3) → filtered (N, 3)."""
    samples = np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(len(t_s), 3))
    out = np.empty_like(samples)
    x_hat = samples[0].copy()
    dx_hat = np.zeros(3)
    out[0] = x_hat
    for i in range(1, len(samples)):
        one_euro_step(x_hat, dx_hat, samples[i - 1], samples[i], float(t_s[i] - t_s[i - 1]),
                      min_cutoff, beta, d_cutoff)
        out[i] = x_hat
    return out
