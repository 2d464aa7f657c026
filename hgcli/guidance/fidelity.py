"""How well the robot followed the hand, against a simulated session's ground truth.

The **grasped point** is the hand's control point at the moment it engaged, fixed to the
engaged link and carried by the *commanded* joint positions. Against the ground truth's
target path (where that point should go) we report, over the frames the target hand is
engaged: the median and 95th percentile distance between how the grasped point moved
since the hand engaged and how the target moved over the same time (each engagement is
anchored at its first frame: the hand's offset from the surface and the tracking error at
that moment are constant offsets, reported apart as ``median_m_absolute``), at zero lag
and at the lag (0–1 s, 10 ms steps) that minimises the median (the smoothing, speed
limit and tracking latency make the robot trail the hand); the share of hand motion
realised (the target's frame-to-frame displacements projected on the grasped point's,
summed over engaged runs); and which of the script's contacts produced an engage event
of that hand on that link.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hgcli.guidance.offline import OfflineResult
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import GroundTruth

CONTACT_SLACK_NS = 500_000_000    # an engage this much before a scripted contact counts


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
    idx = np.flatnonzero(ok)
    # Each engagement is anchored at its first frame: the grasped point is where the hand
    # was when it engaged (tracking error and the hand's offset from the surface included),
    # so what can be compared is how it moved from there, against how the target moved.
    run_start = idx[np.concatenate([[0], np.flatnonzero(np.diff(idx) > 1) + 1])]
    anchor = idx.copy()
    for a in run_start:
        anchor[idx >= a] = a
    pos = np.searchsorted(idx, anchor)
    g_rel = grasp[idx] - grasp[anchor]

    def target_at(shift_s: float) -> F64:
        ts = t[idx].astype(np.float64) - shift_s * 1e9
        return np.stack([np.interp(ts, tt, path[:, c]) for c in range(3)], axis=1)

    def errors(shift_s: float, relative: bool) -> F64:
        tgt = target_at(shift_s)
        if relative:
            return np.asarray(np.linalg.norm(g_rel - (tgt - tgt[pos]), axis=1))
        return np.asarray(np.linalg.norm(grasp[idx] - tgt, axis=1))

    lags = np.arange(0.0, 1.0001, 0.01)
    lag = float(lags[int(np.argmin([np.median(errors(x, True)) for x in lags]))])
    d0 = errors(0.0, True)
    dl = errors(lag, True)
    da = errors(lag, False)
    out.update({
        "median_m": float(np.median(dl)), "p95_m": float(np.percentile(dl, 95)),
        "lag_s": lag,
        "median_m_no_lag": float(np.median(d0)), "p95_m_no_lag": float(np.percentile(d0, 95)),
        "median_m_absolute": float(np.median(da)),
        "motion_realised": _realised(grasp, ok, target_at(lag), idx),
    })
    return out


def _realised(grasp: F64, ok: np.ndarray, target: F64, idx: np.ndarray) -> float:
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
