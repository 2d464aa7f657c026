"""The guidance algorithm written plainly, one frame at a time in numpy: the oracle.

It mirrors the compiled kernel (hgcli/guidance/solver.py) for one hand (the right), the
palm and touch engagement: glitch gate, One Euro filter, dead band, settle and release
speeds, zones (most distal wins), the decomposition with clamping and passes. The tests
and bench/guide_speed.py compare the kernel's joint targets with it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import RobotModel
from hgcli.session.model import HandTrack


def reference(robot: RobotModel, zones: ZoneSet, cfg: GuideConfig, q0: np.ndarray,
              hands: HandTrack, count: int) -> Any:
    """The same algorithm, per frame in plain numpy (one hand, palm, touch): glitch gate →
    One Euro → dead band → settle/release speeds → zones (and the resume of a hand lost
    while holding a link) → the decomposition."""
    q = q0.copy()
    point = prev = raw_prev = x_hat = dx_hat = None
    link, speed = -1, np.inf
    lost: tuple[int, int, np.ndarray] | None = None    # (link, t_ns, point) when lost
    t_last = 0
    out = np.empty((count, robot.dof))
    for i in range(count):
        raw = hands.position[i, 1, 0].astype(float)
        t_i = int(hands.t_ns[i])
        if not np.all(np.isfinite(raw)):         # untracked: let go, remember what it held
            if link >= 0:
                lost = (link, t_i, point.copy())
                link = -1
            raw_prev = None
            out[i] = q
            continue
        dt = (t_i - t_last) * 1e-9
        t_last = t_i
        restart = raw_prev is None
        fresh = restart or np.linalg.norm(raw - raw_prev) > cfg.glitch_speed_m_s * dt
        took, lost = lost, None
        if fresh:
            link = -1
            x_hat, dx_hat, point, speed = raw.copy(), np.zeros(3), raw.copy(), np.inf
        else:
            a_d = 1 / (1 + 1 / (2 * np.pi * cfg.filter_d_cutoff_hz * dt))
            dx_hat = dx_hat + a_d * ((raw - raw_prev) / dt - dx_hat)
            fc = cfg.filter_min_cutoff_hz + cfg.filter_beta * np.linalg.norm(dx_hat)
            x_hat = x_hat + (1 / (1 + 1 / (2 * np.pi * fc * dt))) * (raw - x_hat)
            old = point.copy()
            d = x_hat - point
            if np.linalg.norm(d) > cfg.dead_band_m:
                point = point + (np.linalg.norm(d) - cfg.dead_band_m) / np.linalg.norm(d) * d
            speed = np.linalg.norm(point - old) / dt
        raw_prev = raw
        seg = robot.segment_frames(q)
        if link >= 0 and (speed > cfg.release_speed_m_s or not zones.inside(
                seg, point, link, cfg.release_margin_m)):
            link = -1
        engaged_now = False
        if link < 0 and took is not None and restart:
            was, t_lost, at = took
            gap = t_i - t_lost
            if (cfg.resume and 0 < gap <= cfg.watchdog_s * 1e9
                    and np.linalg.norm(point - at) <= 0.02 + cfg.release_speed_m_s * gap * 1e-9
                    and zones.inside(seg, point, was, cfg.release_margin_m)):
                link, engaged_now, prev = was, True, point.copy()
        if link < 0 and speed < cfg.engage_speed_m_s:
            link = int(zones.contains(seg, point[None])[0])
            engaged_now = link >= 0
            prev = point.copy()
        if link >= 0 and not engaged_now:
            p0, p1 = prev.copy(), prev + cfg.gain * (point - prev)
            for _ in range(cfg.passes):
                if np.linalg.norm(p1 - p0) < 1e-6:
                    break
                origins, axes = robot.joint_axes_world(q)
                for k in range(zones.segment[link] - 1, -1, -1):
                    if np.linalg.norm(p1 - p0) < 1e-6:
                        break
                    o, a = origins[k], axes[k]
                    u, w = p0 - o, p1 - o
                    u, w = u - (u @ a) * a, w - (w @ a) * a
                    if min(np.linalg.norm(u), np.linalg.norm(w)) < 1e-4:
                        continue
                    step = np.arctan2(a @ np.cross(u, w), u @ w)
                    new = np.clip(q[k] + step, robot.lower[k], robot.upper[k])
                    step, q[k] = new - q[k], new
                    r = p0 - o
                    p0 = o + r * np.cos(step) + np.cross(a, r) * np.sin(step) + a * (a @ r) * (
                        1 - np.cos(step))
            prev = point.copy()
        out[i] = q
    return out
