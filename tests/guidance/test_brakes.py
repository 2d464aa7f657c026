"""Brakes within the travel bound the collision reach counts on, and the scaler keeping
folding links outside the margin (an independent sphere-gap oracle). From a review."""

from __future__ import annotations

import numpy as np
import ruckig

from hgcli.guidance.collision import CollisionChecker, CollisionConfig
from hgcli.guidance.collision_scaler import CollisionScaler
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.stop import travel_bound
from hgcli.guidance.trajectory import CommandGenerator
from hgcli.robot import load_robot

ROBOT = load_robot("kr5_arc")
Q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
ZONES = GuidanceSolver(ROBOT, np.eye(4), GuideConfig(), Q0).zones


def _fine_path(traj: ruckig.Trajectory, p0: np.ndarray, dt: float) -> np.ndarray:
    """Oracle: each joint's path (n,) over a trajectory sampled every ``dt`` s."""
    times = np.arange(dt, traj.duration, dt)
    pos = [p0] + [np.array(traj.at_time(t)[0]) for t in times]
    pos.append(np.array(traj.at_time(traj.duration)[0]))
    return np.sum(np.abs(np.diff(np.array(pos), axis=0)), axis=0)


def test_ruckigs_stop_is_taken_when_it_travels_within_the_bound() -> None:
    # A1-A3 cruising, A4-A6 at rest (joint-mode guiding moves a few joints). ruckig's
    # time-synchronised stop is inside the limits, under the speed limit, and no joint of
    # it travels farther than travel_bound (finely sampled, 1/50 cycle). The check adds
    # amax dt^2 / 2 to every joint's path, so a joint at rest (bound 0) or slow (bound
    # below ~2e-4 rad for A6) rejects it: in practice ruckig's stops are never taken.
    gen = CommandGenerator(ROBOT, GuideConfig(), Q0, ZONES)
    gen.set_target(Q0 + np.radians([40.0, 20.0, -30.0, 0.0, 0.0, 0.0]))
    for _ in range(int(0.3 / gen.dt)):
        gen.step()
    otg, inp, traj = ruckig.Ruckig(6), ruckig.InputParameter(6), ruckig.Trajectory(6)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.Time
    inp.current_position, inp.current_velocity = gen.p.tolist(), gen.v.tolist()
    inp.current_acceleration = gen.a.tolist()
    inp.max_velocity = np.maximum(gen.vmax, np.abs(gen.v)).tolist()
    inp.max_acceleration, inp.max_jerk = gen.amax.tolist(), gen.jmax.tolist()
    inp.target_velocity = inp.target_acceleration = [0.0] * 6
    assert otg.calculate(inp, traj) == ruckig.Result.Working
    bound = travel_bound(gen.v, gen.a, gen.amax, gen.jmax)
    assert np.all(_fine_path(traj, gen.p, gen.dt / 50) <= bound)
    assert gen._safe_stop(traj)                       # inside, under the speed limit
    assert gen._ruckig_stop(ruckig.Synchronization.Time)


def test_a_speed_scale_of_zero_brakes_within_the_travel_bound() -> None:
    # The collision scaler's reach counts on this: after a speed scale of 0 no joint
    # travels farther than stop.travel_bound of the state it was given at. Here (velocity
    # scale 0.3, the wrist spinning, A4 at its speed limit and still accelerating) the
    # collinear stop leaves the velocity limit, both ruckig stops fail the travel check,
    # _plan_brake returns False and the generator follows its plan until the next replan
    # (5 cycles): A4 then travels 26 % beyond the bound.
    cfg = GuideConfig(velocity_scale=0.3)
    gen = CommandGenerator(ROBOT, cfg, Q0, ZONES)
    gen.set_target(np.clip(Q0 + np.array([0, 0, 0, -3.0, 0, -3.0]), ROBOT.lower,
                           ROBOT.upper))
    for _ in range(60):
        gen.step()
    bound = travel_bound(gen.v, gen.a, gen.amax, gen.jmax)
    rows = [gen.p.copy()]
    gen.set_speed_scale(0.0)
    while gen.moving and len(rows) < 5000:
        rows.append(gen.step()[0].copy())
    path = np.sum(np.abs(np.diff(np.array(rows), axis=0)), axis=0)
    assert np.all(path <= bound * (1 + 1e-6) + 1e-9), (path, bound)


def test_the_scaler_keeps_folding_links_outside_the_margin_by_their_spheres() -> None:
    # Coverage for the per-group certified gaps (9d5e21b): the scaler (not check()) stops
    # A3 folding the forearm onto the upper arm; the oracle is the brute-force gap of
    # every checked pair's spheres at every commanded position.
    cfg = CollisionConfig(margin_m=0.10, slowdown_m=0.05)
    checker = CollisionChecker(ROBOT, cfg, None)
    gcfg = GuideConfig()
    q0 = np.radians([0.0, -90.0, 100.0, 0.0, 0.0, 0.0])
    gen = CommandGenerator(ROBOT, gcfg, q0, ZONES)
    scaler = CollisionScaler.for_guide(checker, ROBOT, velocity_scale=1.0,
                                       acceleration_scale=1.0, jerk_scale=1.0,
                                       cycle_ns=gcfg.cycle_ns,
                                       speed_points=(ZONES.check_points, ZONES.check_segment))
    target = q0.copy()
    out = []
    for k in range(1000):
        if k % 4 == 0:      # A3 folds on at 0.08 rad per frame (60 Hz)
            target[2] = min(target[2] + 0.08, ROBOT.upper[2])
            gen.set_target(target)
        gen.set_speed_scale(scaler(k * gcfg.cycle_ns, gen.p, gen.v, gen.a, gen.target))
        out.append(gen.step()[0].copy())
    kinds = [e.kind for e in scaler.events]
    sp = checker.spheres
    names = list(sp.names)
    worst = np.inf
    for q in out[::20]:
        x = checker.centers(q)
        for a, b in checker.checked_pairs:
            ia = np.flatnonzero(sp.link == names.index(a))
            ib = np.flatnonzero(sp.link == names.index(b))
            d = np.linalg.norm(x[ia, None] - x[None, ib], axis=2)
            worst = min(worst, float((d - sp.radii[ia, None] - sp.radii[None, ib]).min()))
    assert "collision_slowdown" in kinds
    assert worst <= cfg.margin_m + 0.03        # it got near the margin
    assert worst >= cfg.margin_m - 1e-4
