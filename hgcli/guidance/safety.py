"""The final safety check of a commanded trajectory: limits, speeds, and what they bound.

Checks every command against the joint ranges, the joint velocity and acceleration limits
(times the config's scales) and the Cartesian speed limit on every link point (the check
points of :class:`~hgcli.guidance.zones.ZoneSet`). Positions within a nanoradian outside a
limit (round-off) are clamped; anything beyond that is a violation, counted, and makes the
pipeline refuse to write the trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.speed import max_point_speeds
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel

REL_TOL = 1e-6      # relative slack on velocity, acceleration and speed limits (round-off)
POS_TOL = 1e-9      # rad (m)


@dataclass(frozen=True)
class SafetyReport:
    """Counts of commands beyond each limit, the worst ratios to each limit, and the
    per-command fastest link-point speed ``link_speed`` (M,) m/s."""

    position_violations: int
    velocity_violations: int
    acceleration_violations: int
    speed_violations: int
    max_velocity_ratio: float
    max_acceleration_ratio: float
    max_link_speed_m_s: float
    link_speed: F64

    @property
    def ok(self) -> bool:
        return (self.position_violations + self.velocity_violations
                + self.acceleration_violations + self.speed_violations) == 0

    def to_dict(self) -> dict[str, float | int]:
        return {
            "position_violations": self.position_violations,
            "velocity_violations": self.velocity_violations,
            "acceleration_violations": self.acceleration_violations,
            "speed_violations": self.speed_violations,
            "max_velocity_ratio": self.max_velocity_ratio,
            "max_acceleration_ratio": self.max_acceleration_ratio,
            "max_link_speed_m_s": self.max_link_speed_m_s,
        }


def check_commands(robot: RobotModel, zones: ZoneSet, cfg: GuideConfig, position: F64,
                   velocity: F64, acceleration: F64) -> SafetyReport:
    """Check commands (M, n); clamps round-off excursions of ``position`` in place."""
    lower, upper = robot.lower, robot.upper
    below = position < lower
    above = position > upper
    bad_pos = int(np.count_nonzero((position < lower - POS_TOL) | (position > upper + POS_TOL)))
    position[below] = np.broadcast_to(lower, position.shape)[below]
    position[above] = np.broadcast_to(upper, position.shape)[above]
    vmax = robot.max_velocity * cfg.velocity_scale
    amax = robot.max_acceleration * cfg.acceleration_scale
    vr = np.abs(velocity) / vmax
    ar = np.abs(acceleration) / amax
    speeds = max_point_speeds(np.ascontiguousarray(position), np.ascontiguousarray(velocity),
                              np.ascontiguousarray(robot.segment_origins),
                              np.ascontiguousarray(robot.axes),
                              np.ascontiguousarray(robot.is_prismatic), zones.check_points,
                              zones.check_segment)
    cap = cfg.cartesian_speed_limit_m_s * (1.0 + REL_TOL)
    return SafetyReport(
        position_violations=bad_pos,
        velocity_violations=int(np.count_nonzero(vr > 1.0 + REL_TOL)),
        acceleration_violations=int(np.count_nonzero(ar > 1.0 + REL_TOL)),
        speed_violations=int(np.count_nonzero(speeds > cap)),
        max_velocity_ratio=float(vr.max()) if vr.size else 0.0,
        max_acceleration_ratio=float(ar.max()) if ar.size else 0.0,
        max_link_speed_m_s=float(speeds.max()) if speeds.size else 0.0,
        link_speed=speeds,
    )
