"""How far the grasped point still travels after each stop on a release (measured).

For each ``release_stop`` event of a run, the grasped point of the hand's last engaged
frame is carried by the commanded joint values from the cycle before the stop to the
first cycle at rest: its speed when the stop began and its path length to rest. The
documented bound (docs/guide.md) is ``RELEASE_TRAVEL_M + RELEASE_TRAVEL_S`` times that
speed: 30 mm from the 250 mm/s cap; ``bench/release_travel.py`` measures the envelope.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hgcli.guidance.offline import OfflineResult
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel

RELEASE_TRAVEL_M = 0.010     # m; what a robot still accelerating adds (the jerk ramp)
RELEASE_TRAVEL_S = 0.08      # s; the braking distance per m/s of the grasped point


def release_travel_bound_m(speed_m_s: float) -> float:
    """The documented bound (m) on the travel after a release at ``speed_m_s``."""
    return RELEASE_TRAVEL_M + RELEASE_TRAVEL_S * float(speed_m_s)


def release_travels(robot: RobotModel, zones: ZoneSet, base2world: F64,
                    res: OfflineResult) -> list[dict[str, Any]]:
    """Per ``release_stop``: time (s), speed (m/s) at the stop, travel to rest (m), the
    bound (m) and where the grasped point came to rest (world, m)."""
    fr = res.frames
    dt = float(res.t_ns[1] - res.t_ns[0]) * 1e-9 if len(res.t_ns) > 1 else 0.0
    out: list[dict[str, Any]] = []
    for ev in res.events:
        if ev.kind != "release_stop":
            continue
        held = np.flatnonzero((fr.t_ns < ev.t_ns) & (fr.link >= 0).any(axis=1))
        k0 = int(np.searchsorted(res.t_ns, ev.t_ns))
        if not held.size or k0 < 1 or k0 >= len(res.t_ns) or dt <= 0.0:
            continue
        last = int(held[-1])
        hand = int(np.argmax(fr.link[last] >= 0))
        link, grasp = int(fr.link[last, hand]), fr.grasp_local[last, hand]
        still = np.flatnonzero(~np.any(res.velocity[k0:] != 0.0, axis=1))
        rest = k0 + int(still[0]) if still.size else len(res.t_ns) - 1
        seg = robot.segment_frames(res.position[k0 - 1:rest + 1])[:, zones.segment[link]]
        p = np.einsum("kij,j->ki", seg[:, :3, :3], grasp) + seg[:, :3, 3]
        speed = float(np.linalg.norm(p[1] - p[0]) / dt) if len(p) > 1 else 0.0
        travel = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
        at_rest = base2world[:3, :3] @ p[-1] + base2world[:3, 3]
        out.append({"t_s": ev.t_ns * 1e-9, "speed_m_s": speed, "travel_m": travel,
                    "bound_m": release_travel_bound_m(speed),
                    "rest_point": [float(x) for x in at_rest]})
    return out
