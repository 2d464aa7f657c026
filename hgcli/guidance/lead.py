"""The bounded lead: how far the target may run ahead of the commanded robot.

The solver turns the hand's motion into a target; the command generator follows it at most
at the Cartesian speed cap. A hand faster than the cap would let the target run ahead
without bound (a real hand moves at a median 0.1–0.35 m/s, peaks to 1 m/s), and a robot
that trails its target far keeps moving long after the hand stopped. So, before each
frame's target goes to the generator, the driver measures the **lead** at the grasped
point: the distance between the grasped point carried by the target and by the commanded
joint values. Above ``bound_m`` the target is pulled back along the straight joint-space
segment toward the commanded values until the lead is the bound, and the solver
**re-anchors** there (:meth:`GuidanceSolver.reanchor`): the hand keeps its link, the grasp
slides along it by what the robot could not follow. The robot then follows at the cap and
stops within the bound once the hand stops.

:class:`LeadStats` collects what happened per engagement (lead while engaged, re-anchor
count and slide) for the summary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel

PULL_STEPS = 48          # candidate pull-backs tried at once along the segment


@dataclass(frozen=True)
class Bounded:
    """One frame's target after the bound: ``q`` (n,), the lead before (m), the distance
    the target was pulled back at the grasped point (m, 0 when within the bound)."""

    q: F64
    lead_m: float
    slide_m: float


class LeadBound:
    """Pull targets back to within ``bound_m`` of the commanded joint values."""

    def __init__(self, robot: RobotModel, zones: ZoneSet, bound_m: float) -> None:
        self.robot = robot
        self.zones = zones
        self.bound_m = float(bound_m)
        self._s = np.linspace(0.0, 1.0, PULL_STEPS + 1)

    def _points(self, q: F64, links: NDArray[Any], grasp: F64) -> F64:
        """Grasped points (..., H, 3) in the base frame for joint values (..., n), the
        engaged hands' zone indices ``links`` (H,) and grasp points ``grasp`` (H, 3)."""
        seg = self.robot.segment_frames(q)[..., self.zones.segment[links], :, :]
        out: F64 = np.einsum("...hij,hj->...hi", seg[..., :3, :3], grasp) + seg[..., :3, 3]
        return out

    def lead(self, target: F64, commanded: F64, link: NDArray[Any], grasp: F64) -> float:
        """The largest lead (m) over the engaged hands (``link`` (2,) zone or -1, ``grasp``
        (2, 3) in the link's segment frame); 0 when no hand is engaged."""
        hands = np.flatnonzero(np.asarray(link) >= 0)
        if not hands.size:
            return 0.0
        links, g = np.asarray(link)[hands].astype(np.int64), grasp[hands]
        pts = self._points(np.stack([target, commanded]), links, g)
        return float(np.max(np.linalg.norm(pts[0] - pts[1], axis=-1)))

    def apply(self, target: F64, commanded: F64, link: NDArray[Any], grasp: F64) -> Bounded:
        """The target (n,) within the bound of ``commanded`` (n,) at every engaged hand's
        grasped point: the farthest point of the joint-space segment from ``commanded``
        to ``target`` whose lead is at most the bound."""
        hands = np.flatnonzero(np.asarray(link) >= 0)
        if not hands.size:
            return Bounded(target, 0.0, 0.0)
        links, g = np.asarray(link)[hands].astype(np.int64), grasp[hands]
        pts = self._points(np.stack([target, commanded]), links, g)
        lead = float(np.max(np.linalg.norm(pts[0] - pts[1], axis=-1)))
        if lead <= self.bound_m:
            return Bounded(target, lead, 0.0)
        cand = commanded + self._s[:, None] * (target - commanded)
        p = self._points(cand, links, g)
        leads = np.max(np.linalg.norm(p - pts[1], axis=-1), axis=-1)
        ok = np.flatnonzero(leads <= self.bound_m)
        best = int(ok[-1]) if ok.size else 0      # s = 0 (the commanded values) always is
        lo, hi = self._s[best], self._s[min(best + 1, PULL_STEPS)]
        for _ in range(12):   # refine between the last candidate inside and the next one
            mid = 0.5 * (lo + hi)
            pm = self._points(commanded + mid * (target - commanded), links, g)
            if float(np.max(np.linalg.norm(pm - pts[1], axis=-1))) <= self.bound_m:
                lo = mid
            else:
                hi = mid
        q = commanded + lo * (target - commanded)
        pq = self._points(q, links, g)
        slide = float(np.max(np.linalg.norm(pts[0] - pq, axis=-1)))
        return Bounded(q, lead, slide)


@dataclass
class LeadStats:
    """Per engagement: the lead at each engaged frame (after the bound), the re-anchor
    count and the total and largest slide (m)."""

    bound_m: float
    engagements: list[dict[str, Any]] = field(default_factory=list)
    _leads: list[float] = field(default_factory=list)
    _open: bool = False
    _sliding: bool = False

    def frame(self, engaged: bool, t_ns: int, lead_m: float, slide_m: float) -> bool:
        """Record one frame (``lead_m`` the lead before the bound, ``slide_m`` the pull);
        True when it starts a run of re-anchored frames (one event per run)."""
        first = slide_m > 0.0 and not self._sliding
        self._sliding = slide_m > 0.0
        if not engaged:
            self._close()
            return False
        if not self._open:
            self.engagements.append({"t_s": t_ns * 1e-9, "reanchors": 0, "slide_m": 0.0,
                                     "max_slide_m": 0.0})
            self._leads = []
            self._open = True
        e = self.engagements[-1]
        self._leads.append(min(lead_m, self.bound_m) if slide_m > 0.0 else lead_m)
        if slide_m > 0.0:
            e["reanchors"] += 1
            e["slide_m"] += slide_m
            e["max_slide_m"] = max(e["max_slide_m"], slide_m)
        return first

    def _close(self) -> None:
        if self._open and self._leads:
            lead = np.asarray(self._leads)
            e = self.engagements[-1]
            e["frames"] = len(lead)
            e["lead_median_m"] = float(np.median(lead))
            e["lead_p95_m"] = float(np.percentile(lead, 95))
            e["lead_max_m"] = float(lead.max())
        self._open = False

    def summary(self) -> dict[str, Any]:
        """The ``lead`` block of the trajectory summary."""
        self._close()
        done = [e for e in self.engagements if "frames" in e]
        return {
            "bound_m": self.bound_m,
            "engagements": len(done),
            "reanchored_engagements": sum(e["reanchors"] > 0 for e in done),
            "reanchors": sum(e["reanchors"] for e in done),
            "slide_m": float(sum(e["slide_m"] for e in done)),
            "max_lead_m": max((e["lead_max_m"] for e in done), default=0.0),
            "per_engagement": done,
        }
