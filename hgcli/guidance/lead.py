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

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import I64
from hgcli.guidance._jit import jit
from hgcli.guidance.kinematics import chain_frames
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel

if TYPE_CHECKING:
    from hgcli.session.artifacts import Event

PULL_STEPS = 16          # bisection steps along the segment (the bound to 2^-16 of it)


@jit
def _max_lead(q: F64, ref: F64, origins: F64, axes: F64, prismatic: NDArray[np.bool_],
              segs: I64, grasp: F64, seg: F64, joint: F64, motion: F64) -> float:
    """The largest distance (m) between the grasped points (``grasp`` (H, 3) on segments
    ``segs`` (H,)) at joint values ``q`` (n,) and the points ``ref`` (H, 3)."""
    chain_frames(q, origins, axes, prismatic, seg, joint, motion)
    worst = 0.0
    for h in range(segs.shape[0]):
        f = seg[segs[h]]
        d2 = 0.0
        for c in range(3):
            x = (f[c, 0] * grasp[h, 0] + f[c, 1] * grasp[h, 1] + f[c, 2] * grasp[h, 2]
                 + f[c, 3] - ref[h, c])
            d2 += x * x
        worst = max(worst, math.sqrt(d2))
    return worst


@jit
def _pull_back(target: F64, commanded: F64, origins: F64, axes: F64,
               prismatic: NDArray[np.bool_], segs: I64, grasp: F64, bound: float,
               out: F64) -> tuple[float, float]:
    """Write into ``out`` (n,) the farthest point of the joint segment from ``commanded``
    to ``target`` whose lead is at most ``bound``; returns (lead of ``target``, how far
    the grasped point was pulled back). One compiled call: a live driver runs this next
    to the controller clock, and Python-level steps would each give the lock away."""
    n = target.shape[0]
    h_count = segs.shape[0]
    seg = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    at_cmd = np.empty((h_count, 3))
    at_tgt = np.empty((h_count, 3))
    for which in range(2):
        chain_frames(commanded if which == 0 else target, origins, axes, prismatic, seg,
                     joint, motion)
        for h in range(h_count):
            f = seg[segs[h]]
            for c in range(3):
                v = (f[c, 0] * grasp[h, 0] + f[c, 1] * grasp[h, 1] + f[c, 2] * grasp[h, 2]
                     + f[c, 3])
                if which == 0:
                    at_cmd[h, c] = v
                else:
                    at_tgt[h, c] = v
    lead = 0.0
    for h in range(h_count):
        d2 = 0.0
        for c in range(3):
            d2 += (at_tgt[h, c] - at_cmd[h, c]) ** 2
        lead = max(lead, math.sqrt(d2))
    for k in range(n):
        out[k] = target[k]
    if lead <= bound:
        return lead, 0.0
    lo, hi = 0.0, 1.0
    q = np.empty(n)
    for _ in range(PULL_STEPS):
        mid = 0.5 * (lo + hi)
        for k in range(n):
            q[k] = commanded[k] + mid * (target[k] - commanded[k])
        if _max_lead(q, at_cmd, origins, axes, prismatic, segs, grasp, seg, joint,
                     motion) <= bound:
            lo = mid
        else:
            hi = mid
    for k in range(n):
        out[k] = commanded[k] + lo * (target[k] - commanded[k])
    return lead, _max_lead(out, at_tgt, origins, axes, prismatic, segs, grasp, seg, joint,
                           motion)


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
        self._origins = np.ascontiguousarray(robot.segment_origins)
        self._axes = np.ascontiguousarray(robot.axes)
        self._prismatic = np.ascontiguousarray(robot.is_prismatic)
        self._out = np.empty(robot.dof)
        # compile (or load) the kernel now, not in the first engaged frame
        self.apply(np.zeros(robot.dof), np.zeros(robot.dof), np.array([0, -1]),
                   np.zeros((2, 3)))

    def apply(self, target: F64, commanded: F64, link: NDArray[Any], grasp: F64) -> Bounded:
        """The target (n,) within the bound of ``commanded`` (n,) at every engaged hand's
        grasped point (``link`` (2,) zone or -1, ``grasp`` (2, 3) in the link's segment
        frame): the farthest point of the joint-space segment from ``commanded`` to
        ``target`` whose lead is at most the bound."""
        hands = np.flatnonzero(np.asarray(link) >= 0)
        if not hands.size:
            return Bounded(np.asarray(target), 0.0, 0.0)
        segs = np.ascontiguousarray(self.zones.segment[np.asarray(link)[hands]], np.int64)
        g = np.ascontiguousarray(np.asarray(grasp)[hands], np.float64)
        lead, slide = _pull_back(np.ascontiguousarray(target, np.float64),
                                 np.ascontiguousarray(commanded, np.float64), self._origins,
                                 self._axes, self._prismatic, segs, g, self.bound_m,
                                 self._out)
        if slide <= 0.0 and lead <= self.bound_m:
            return Bounded(np.asarray(target), lead, 0.0)
        return Bounded(self._out.copy(), lead, max(slide, 1e-12))


def reanchor_event(t_ns: int, bounded: Bounded) -> Event:
    """The ``reanchor`` event of a frame whose target was pulled back."""
    from hgcli.session.artifacts import Event

    return Event(t_ns, "reanchor", -1, "", f"lead {bounded.lead_m * 1e3:.0f} mm, grasp slid "
                 f"{bounded.slide_m * 1e3:.0f} mm")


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
