"""How well the robot followed the hand, against a simulated session's ground truth.

The **grasped point** is the hand's control point at the moment it engaged, fixed to the
engaged link and carried by the *commanded* joint positions. Against the ground truth's
target path (where that point should go) we report, over the frames the target hand is
engaged: the median and 95th percentile distance at zero lag and at the lag (0–1 s, 10 ms
steps) that minimises the median (the smoothing, speed limit and tracking latency make the
robot trail the hand); the share of hand motion realised (the target's frame-to-frame
displacements projected on the grasped point's, summed over engaged runs); and which of
the script's contacts produced an engage event of that hand on that link.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hgcli.guidance.offline import OfflineResult
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import GroundTruth

CONTACT_SLACK_NS = 250_000_000    # an engage this much before a scripted contact counts


def grasped_points(robot: RobotModel, zones: ZoneSet, base2world: F64, res: OfflineResult,
                   hand: int) -> tuple[F64, F64]:
    """World grasped point (F, 3) of ``hand`` at each frame (NaN when not engaged), and the
    commanded joint values (F, n) at the frame times."""
    fr = res.frames
    t = fr.t_ns.astype(np.float64)
    tc = res.t_ns.astype(np.float64)
    q = np.stack([np.interp(t, tc, res.position[:, j]) for j in range(robot.dof)], axis=1)
    out = np.full((len(t), 3), np.nan)
    link = fr.link[:, hand].astype(np.int64)
    sel = np.flatnonzero(link >= 0)
    if sel.size:
        seg = robot.segment_frames(q[sel])
        frames = seg[np.arange(sel.size), zones.segment[link[sel]]]
        local = fr.grasp_local[sel, hand]
        base = np.einsum("fij,fj->fi", frames[:, :3, :3], local) + frames[:, :3, 3]
        out[sel] = base @ base2world[:3, :3].T + base2world[:3, 3]
    return out, q


def fidelity(robot: RobotModel, zones: ZoneSet, base2world: F64, res: OfflineResult,
             gt: GroundTruth) -> dict[str, Any]:
    """The fidelity summary (distances in m, lag in s) of a run against ground truth."""
    out: dict[str, Any] = {}
    out["contacts"] = _contacts(res, gt)
    if gt.target_t_ns is None or gt.target_path is None or len(gt.target_t_ns) < 2:
        return out
    hand = gt.target_hand
    if hand not in (0, 1):
        hand = int(np.argmax((res.frames.link >= 0).sum(axis=0)))
    grasp, _ = grasped_points(robot, zones, base2world, res, hand)
    t = res.frames.t_ns
    tt = gt.target_t_ns.astype(np.float64)
    ok = np.isfinite(grasp[:, 0]) & (t >= tt[0]) & (t <= tt[-1])
    if gt.target_link and gt.target_link in zones.link_names:
        ok &= res.frames.link[:, hand] == zones.link_names.index(gt.target_link)
    out["engaged_frames"] = int(ok.sum())
    if ok.sum() < 2:
        return out

    path = gt.target_path

    def target_at(shift_s: float) -> F64:
        ts = t[ok].astype(np.float64) - shift_s * 1e9
        return np.stack([np.interp(ts, tt, path[:, c]) for c in range(3)], axis=1)

    best = (np.inf, 0.0)
    for lag in np.arange(0.0, 1.0001, 0.01):
        med = float(np.median(np.linalg.norm(grasp[ok] - target_at(lag), axis=1)))
        if med < best[0]:
            best = (med, float(lag))
    lag = best[1]
    d0 = np.linalg.norm(grasp[ok] - target_at(0.0), axis=1)
    dl = np.linalg.norm(grasp[ok] - target_at(lag), axis=1)
    out.update({
        "median_m": float(np.median(dl)), "p95_m": float(np.percentile(dl, 95)),
        "lag_s": lag,
        "median_m_no_lag": float(np.median(d0)), "p95_m_no_lag": float(np.percentile(d0, 95)),
        "motion_realised": _realised(grasp, ok, target_at(lag)),
    })
    return out


def _realised(grasp: F64, ok: np.ndarray, target: F64) -> float:
    idx = np.flatnonzero(ok)
    g = grasp[idx]
    runs = np.diff(idx) == 1   # consecutive engaged frames
    dg = np.diff(g, axis=0)[runs]
    dt = np.diff(target, axis=0)[runs]
    den = float(np.sum(dt * dt))
    return float(np.sum(dg * dt) / den) if den > 0 else float("nan")


def _contacts(res: OfflineResult, gt: GroundTruth) -> dict[str, Any]:
    engages = [e for e in res.events if e.kind == "engage"]
    matched = 0
    for c in gt.contacts:
        if any(e.hand == c.hand and e.link == c.link
               and c.start_ns - CONTACT_SLACK_NS <= e.t_ns <= c.end_ns for e in engages):
            matched += 1
    spurious = sum(
        1 for e in engages
        if not any(e.hand == c.hand and c.start_ns - CONTACT_SLACK_NS <= e.t_ns <= c.end_ns
                   for c in gt.contacts))
    return {"scripted": len(gt.contacts), "matched": matched, "spurious_engages": spurious}
