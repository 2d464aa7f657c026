"""How well the robot followed the hand, against a simulated session's ground truth.

The **grasped point** is the hand's control point at the moment it engaged, fixed to the
engaged link and carried by the *commanded* joint positions. Against the ground truth's
target path (where that point should go) we report, over the frames the target hand is
engaged: the median and 95th percentile distance between how the grasped point moved
since the hand engaged and how the target moved over the same time (each engagement is
anchored at its first frame: the hand's offset from the surface and the tracking error at
that moment are constant offsets, reported apart as ``median_m_absolute``), at zero lag
and at the lag (0–1 s, 10 ms steps) that minimises the median (the smoothing, speed
limit and tracking latency make the robot trail the hand; the lagged target starts at the
engagement, not before it: :func:`moved_since_engage`); the share of hand motion
realised (the target's frame-to-frame displacements projected on the grasped point's,
summed over engaged runs); and which of the script's contacts produced an engage event
of that hand on that link.

When the ground truth knows the headset's slow tracking drift (the simulator's), the same
distances are also reported against the hand as the headset tracked it (``tracked``: the
truth plus the part of the drift the engaged link can follow, the guidance's own error),
and for that drift alone (``drift_floor``: what a robot following the tracked hand
perfectly would score against the truth).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from hgcli.guidance.offline import OfflineResult
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import GroundTruth

CONTACT_SLACK_NS = 500_000_000    # an engage this much before a scripted contact counts
LAGS_S = np.arange(0.0, 1.0001, 0.01)   # the lags tried (s)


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
    grasp, q_frames = grasped_points(robot, zones, base2world, res, hand)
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
    anchor = engagement_anchors(idx)
    g_rel = grasp[idx] - grasp[anchor]
    t_frames = t[idx].astype(np.float64)
    t_anchor = t[anchor].astype(np.float64)

    def target_at(shift_s: float, along: F64 = path) -> F64:
        ts = t_frames - shift_s * 1e9
        return np.stack([np.interp(ts, tt, along[:, c]) for c in range(3)], axis=1)

    def moved(shift_s: float, along: F64 = path) -> F64:
        return moved_since_engage(t_frames, t_anchor, tt, along, shift_s)

    def errors(shift_s: float, relative: bool) -> F64:
        if relative:
            return np.asarray(np.linalg.norm(g_rel - moved(shift_s), axis=1))
        return np.asarray(np.linalg.norm(grasp[idx] - target_at(shift_s), axis=1))

    lag = best_lag(lambda x: errors(x, True))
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
    if gt.target_drift is not None and gt.target_drift.shape == path.shape:
        # The headset's slow drift moves the hand it reports; no filter can tell it from
        # motion. What of it the grasped point can follow is its part in the directions
        # the engaged link's joints move that point (a link on one joint follows only the
        # tangent): against the truth plus that part is the guidance's own error; that
        # part alone, measured the same way, is the floor against the truth.
        proj = _reachable(robot, zones, base2world, res, hand, idx, grasp[idx],
                          q_frames[idx])
        drift_path: F64 = gt.target_drift

        def seen(shift_s: float) -> F64:          # the drift, relative and reachable
            out: F64 = np.einsum("fij,fj->fi", proj, moved(shift_s, drift_path))
            return out

        def tracked_errors(shift_s: float) -> F64:
            return np.asarray(np.linalg.norm(g_rel - moved(shift_s) - seen(shift_s),
                                             axis=1))

        lag_t = best_lag(tracked_errors)
        dt = tracked_errors(lag_t)
        floor = np.linalg.norm(seen(0.0), axis=1)
        out["tracked"] = {"median_m": float(np.median(dt)),
                          "p95_m": float(np.percentile(dt, 95)), "lag_s": lag_t}
        out["drift_floor"] = {"median_m": float(np.median(floor)),
                              "p95_m": float(np.percentile(floor, 95))}
    return out


def engagement_anchors(idx: np.ndarray) -> np.ndarray:
    """For engaged frame indices ``idx`` (F,), increasing, the first frame of each one's run
    of consecutive frames (F,): where its engagement is anchored."""
    starts = idx[np.concatenate([[0], np.flatnonzero(np.diff(idx) > 1) + 1])]
    return np.asarray(starts[np.searchsorted(starts, idx, side="right") - 1])


def best_lag(errors: Callable[[float], F64]) -> float:
    """The lag (s) of :data:`LAGS_S` at which ``errors(lag)`` (F,) has the least median."""
    return float(LAGS_S[int(np.argmin([np.median(errors(x)) for x in LAGS_S]))])


def moved_since_engage(t_ns: F64, anchor_ns: F64, path_t_ns: F64, path: F64,
                       shift_s: float) -> F64:
    """How ``path`` (P, 3) at times ``path_t_ns`` (P,) moved from each frame's engagement
    anchor ``anchor_ns`` (F,) to the frame ``t_ns`` (F,), seen ``shift_s`` late: from the
    anchor to ``max(t - shift, anchor)``, (F, 3). A robot that trails the hand by the lag
    starts when the hand engages; what the hand did before is not expected of it (a hand
    that engages while moving would otherwise count ``speed x lag`` as error for the rest
    of the contact)."""
    ts = np.maximum(t_ns - shift_s * 1e9, anchor_ns)
    out: F64 = np.stack([np.interp(ts, path_t_ns, path[:, c])
                         - np.interp(anchor_ns, path_t_ns, path[:, c]) for c in range(3)],
                        axis=1)
    return out


def _reachable(robot: RobotModel, zones: ZoneSet, base2world: F64, res: OfflineResult,
               hand: int, idx: np.ndarray, point_w: F64, q: F64) -> F64:
    """Per engaged frame ``idx`` (F,), the world projection (F, 3, 3) onto the directions
    the joints below the engaged link can move the grasped point ``point_w`` (F, 3): the
    column space of its linear Jacobian at the commanded joint values ``q`` (F, n)."""
    fr = res.frames
    rot = base2world[:3, :3]
    p = (point_w - base2world[:3, 3]) @ rot                           # base frame
    origins, dirs = robot.joint_axes_world(q)                          # (F, n, 3)
    seg = zones.segment[fr.link[idx, hand].astype(np.int64)]           # (F,)
    active = np.arange(robot.dof)[None, :] < seg[:, None]              # (F, n)
    prism = robot.is_prismatic[None, :, None]
    lin = np.where(prism, dirs, np.cross(dirs, p[:, None, :] - origins))
    jac = np.swapaxes(np.where(active[..., None], lin, 0.0), 1, 2)     # (F, 3, n)
    proj_b = jac @ np.linalg.pinv(jac, rcond=1e-6)                     # (F, 3, 3)
    out: F64 = rot @ proj_b @ rot.T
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
