"""The hooks of the guidance solver and command generator, built from the config.

:func:`attach_hooks` gives a :class:`~hgcli.guidance.solver.GuidanceSolver` its gain provider
(online scaling), its end-effector hook (``mode`` ``ee`` or ``auto``) and, with collision
awareness on, builds the checker for the session's spatial mesh and the speed scaler for
the command generator. Both the offline pipeline and the real-time loop use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hgcli.robot.model import F64

if TYPE_CHECKING:
    from hgcli.guidance.collision import CollisionChecker
    from hgcli.guidance.collision_scaler import CollisionScaler
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.ee_drag import EeDragHook
    from hgcli.guidance.scaling import GainSchedule
    from hgcli.guidance.solver import GuidanceSolver
    from hgcli.session.artifacts import Event
    from hgcli.session.model import SpatialMesh


@dataclass
class Hooks:
    """What :func:`attach_hooks` built (None where the config leaves a feature off)."""

    gain: GainSchedule | None = None
    ee: EeDragHook | None = None
    checker: CollisionChecker | None = None
    scaler: CollisionScaler | None = None
    setup_s: dict[str, float] = field(default_factory=dict)

    def events(self) -> list[Event]:
        """Events the hooks recorded outside the solver (collision slow-downs and stops)."""
        return list(self.scaler.events) if self.scaler is not None else []

    def start_warnings(self, q0: F64) -> list[str]:
        """Warnings about the start at joint values ``q0`` (n,): a robot already deep in
        the collision slow-down band (under half speed) is held from the first frame on
        every motion that closes that gap, and that is often the robot's own cabling left
        in the scan."""
        if self.checker is None:
            return []
        start = self.checker.clearance(np.asarray(q0, np.float64))
        share = self.checker.factor(start.distance)
        if share >= 0.5:       # at the band's edge motion is only a little slower
            return []
        return [f"collision: at the start {start.link} is {start.distance * 1e3:.0f} mm from "
                f"{start.other} (margin {self.checker.cfg.margin_m * 1e3:.0f} mm), so motion "
                f"toward it goes at most {100 * share:.0f} % of its speed; if that is the "
                "robot's own cabling or tool in the scan, raise [guide.collision] "
                "robot_clearance_m or tool_clearance_m"]

    def summary(self, events: Sequence[Event] = ()) -> dict[str, Any]:
        """Numbers for the trajectory summary; the slow-downs and stops are counted over
        ``events``, the run's (the scaler's, and the targets cut back by the frame check
        or the end-effector drag), so they agree with the trajectory's events."""
        out: dict[str, Any] = {}
        if self.scaler is not None and self.checker is not None:
            every = [*events] or self.scaler.events
            cfg = self.checker.cfg
            out["collision"] = {
                "margin_m": cfg.margin_m,
                "slowdown_m": cfg.slowdown_m,
                "min_clearance_m": float(self.scaler.min_clearance),
                "closest": list(self.scaler.where),
                "environment_points": len(self.checker.env.points),
                "spheres": len(self.checker.spheres.radii),
                "checked_pairs": len(self.checker.pairs),
                "checks": self.scaler.checks,
                "slowdowns": sum(e.kind == "collision_slowdown" for e in every),
                "stops": sum(e.kind == "collision_stop" for e in every),
            }
        if self.setup_s:
            out["hook_setup_s"] = dict(self.setup_s)
        return out


def attach_hooks(solver: GuidanceSolver, cfg: GuideConfig, *, mesh: SpatialMesh | None = None,
                 q_seed: F64 | None = None, t0_ns: int | None = None) -> Hooks:
    """Give ``solver`` the gain and end-effector hooks its config asks for; build the
    collision checker (against ``mesh``, the robot at ``q_seed`` removed) when enabled."""
    import time

    hooks = Hooks()
    if cfg.scaling.active:
        from hgcli.guidance.scaling import GainSchedule

        hooks.gain = GainSchedule(cfg.scaling, cfg.gain, t0_ns)
        solver.gain_provider = hooks.gain
    if cfg.collision.enabled:
        from hgcli.guidance.collision import CollisionChecker
        from hgcli.guidance.collision_scaler import CollisionScaler

        started = time.perf_counter()
        q_ref = solver.q.copy() if q_seed is None else np.asarray(q_seed, np.float64)
        if mesh is not None and len(mesh.vertices):
            hooks.checker = CollisionChecker.for_session(solver.robot, mesh,
                                                         solver.base2world, q_ref,
                                                         cfg.collision)
        else:
            hooks.checker = CollisionChecker(solver.robot, cfg.collision, None,
                                             reference_q=q_ref[None])
        # The scaler runs on the controller clock, the frame checks elsewhere: own buffers.
        hooks.scaler = CollisionScaler.for_guide(
            hooks.checker.fork(), solver.robot, velocity_scale=cfg.velocity_scale,
            acceleration_scale=cfg.acceleration_scale, jerk_scale=cfg.jerk_scale,
            cycle_ns=cfg.cycle_ns, cartesian_limit_m_s=cfg.cartesian_speed_limit_m_s,
            speed_points=(solver.zones.check_points, solver.zones.check_segment))
        hooks.setup_s["collision"] = time.perf_counter() - started
    if cfg.mode in ("ee", "auto"):
        from hgcli.guidance.ee_drag import EeDragHook

        z = solver.zones
        hooks.ee = EeDragHook(solver.robot, cfg.ee, z.link_names, solver.world2base,
                              hooks.checker, speed_points=(z.check_points, z.check_segment),
                              speed_budget_m_s=cfg.speed_margin * cfg.cartesian_speed_limit_m_s)
        solver.ee = hooks.ee
    return hooks
