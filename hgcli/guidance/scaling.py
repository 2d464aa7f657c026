"""Online scaling: the gain on hand motion changes during a session, without stopping.

Two sources, multiplied: a **schedule** in the config (``[guide.scaling] schedule``, pairs of
seconds from the start of the recording and a gain, each in force until the next; before
the first entry the ``[guide] gain``), and a **gesture** of the free hand:

- The gesture hand is ``scaling.hand`` (default the left; the right hand guides). Its
  thumb-tip to index-tip distance (the pinch aperture) sets the factor: at
  ``pinch_min_m`` (fingers together) and below it is ``gain_min`` (fine work, 0.2x), at
  ``pinch_max_m`` (a wide pinch) and above ``gain_max`` (coarse, 2x), log-linear between,
  so equal finger movements change the gain by equal ratios (1x at about 8 cm with the
  defaults).
- Smoothing: a first-order low-pass with time constant ``smoothing_s`` on the log gain,
  then a hysteresis: the gain in force changes only when the smoothed value moves more than
  ``hysteresis`` (relative, default 5 %) away from it, so tremor of the fingers does not
  make the gain flicker.
- When the gesture hand is not tracked (out of view, or its tips invalid), the gain holds
  its last value: lowering the hand keeps the gain it set.

The provider is stateful (frames must come in time order) and serves both a whole
recording at once and one frame at a time; the guidance solver records the gain of every
frame and the command generator the gain in force at each command.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.guidance.config import ScalingConfig

THUMB_TIP, INDEX_TIP = 5, 10
POSITION_VALID = 0x2


def gesture_gain(aperture_m: F64, cfg: ScalingConfig) -> F64:
    """The target gain (k,) for pinch apertures (k,) in metres (log-linear map, clamped)."""
    u = np.clip((np.asarray(aperture_m, np.float64) - cfg.pinch_min_m)
                / (cfg.pinch_max_m - cfg.pinch_min_m), 0.0, 1.0)
    out: F64 = cfg.gain_min * (cfg.gain_max / cfg.gain_min) ** u
    return out


class GainSchedule:
    """The guidance solver's ``gain`` hook: ``(t_ns (N,), position (N, 2, 26, 3), flags
    (N, 2, 26)) -> gain (N,)``, schedule times gesture, state kept between calls."""

    def __init__(self, cfg: ScalingConfig, base_gain: float, t0_ns: int | None = None) -> None:
        self.cfg = cfg
        self.base_gain = float(base_gain)
        self.t0_ns = t0_ns
        self._hand = 0 if cfg.hand == "left" else 1
        self._log_smooth: float | None = None
        self._log_held = 0.0
        self._last_ns: int | None = None
        times = [t for t, _ in cfg.schedule]
        self._times_ns = np.array([round(t * 1e9) for t in times], np.int64)
        self._gains = np.array([g for _, g in cfg.schedule], np.float64)
        self.last = float(base_gain)   # the gain of the last frame served

    def schedule_gain(self, t_ns: NDArray[np.int64]) -> F64:
        """The schedule's gain (N,) at times ``t_ns`` (N,) (the base gain before it)."""
        t = np.asarray(t_ns, np.int64)
        if self.t0_ns is None:
            self.t0_ns = int(t[0]) if len(t) else 0
        if len(self._times_ns) == 0:
            return np.full(len(t), self.base_gain)
        k = np.searchsorted(self._times_ns, t - self.t0_ns, side="right") - 1
        return np.where(k >= 0, self._gains[np.maximum(k, 0)], self.base_gain)

    def __call__(self, t_ns: NDArray[np.int64], position: NDArray[np.float32],
                 flags: NDArray[np.uint8]) -> F64:
        t = np.asarray(t_ns, np.int64)
        base = self.schedule_gain(t)
        if not self.cfg.gesture:
            if len(base):
                self.last = float(base[-1])
            return base
        h = self._hand
        tips = np.asarray(position)[:, h, [THUMB_TIP, INDEX_TIP], :].astype(np.float64)
        ok = np.all((np.asarray(flags)[:, h, [THUMB_TIP, INDEX_TIP]] & POSITION_VALID) != 0,
                    axis=1) & np.all(np.isfinite(tips), axis=(1, 2))
        aperture = np.linalg.norm(tips[:, 0] - tips[:, 1], axis=1)
        target = np.log(gesture_gain(np.where(ok, aperture, 0.0), self.cfg))
        factor = np.empty(len(t))
        tau = self.cfg.smoothing_s
        band = math.log1p(self.cfg.hysteresis)
        for i in range(len(t)):
            if ok[i]:
                if self._log_smooth is None:
                    self._log_smooth = self._log_held = float(target[i])
                else:
                    dt = 0.0 if self._last_ns is None else (int(t[i]) - self._last_ns) * 1e-9
                    alpha = 1.0 if tau == 0 else 1.0 - math.exp(-max(dt, 0.0) / tau)
                    self._log_smooth += alpha * (float(target[i]) - self._log_smooth)
                    if abs(self._log_smooth - self._log_held) > band:
                        self._log_held = self._log_smooth
                self._last_ns = int(t[i])
            factor[i] = math.exp(self._log_held) if self._log_smooth is not None else 1.0
        out: F64 = np.clip(base * factor, 0.0, 10.0)
        if len(out):
            self.last = float(out[-1])
        return out
