"""``hgcli drive``: play a session's guided trajectory on a robot over RSI.

Steps, each on the robot's clock once the robot is connected:

1. **connect**: listen, take the robot's first packet (its measured axes AIPos and the
   setpoints ASPos at connection, which AK is relative to), start answering (holding);
2. **plan**: the approach from the measured pose to the trajectory's start, jerk-limited by
   the command generator of ``guide`` at a reduced speed (10 % of joint speed, 50 mm/s on
   every link point by default), then the trajectory's samples, all into the feed; every
   command is run through a dry copy of the boundary first, and a plan that any limit
   (joints ∩ the declared AXISCORR window, step, acceleration, 250 mm/s) would change is
   refused before anything moves;
3. **confirm**: the caller's prompt (``--yes`` for scripts), while the robot holds;
4. **move**: the loop (:mod:`hgcli.live.rsi.loop`) plays the feed one command per packet;
   Ctrl-C and every fault brake to rest;
5. **record**: per cycle what was received and sent, into ``SESSION/drive.npz`` and the
   report with the monitor events into ``SESSION/drive.toml``.
"""

from __future__ import annotations

import gc
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.errors import LiveError
from hgcli.live.monitors import (
    BoundaryMonitor,
    FollowingMonitor,
    Limits,
    Violation,
    corr_window,
)
from hgcli.live.rsi.endpoint import EndpointOptions, LinkStats, RsiEndpoint
from hgcli.live.rsi.loop import PHASES, CommandFeed, LoopResult, RsiLoop
from hgcli.robot.model import F64
from hgcli.scheduling import priority_raised, raise_priority

CYCLE_TOL_S = 1e-7


@dataclass(frozen=True)
class DriveOptions:
    """``corr_limits_deg``: the AXISCORR window about the pose at connection, ± degrees per
    axis (one number for all, or six); ``approach_velocity_scale`` and
    ``approach_speed_m_s`` bound the approach; ``following_deg`` the following-error bound,
    ``following_delay`` the cycles AIPos lags behind AK beyond one; ``hold_cycles`` how
    long to hold at rest before the end; ``priority`` the SCHED_FIFO priority of the
    answering thread (0: normal; needs the right to); ``switch_interval_s`` the interpreter's thread
    switch interval while driving (the answer path waits at most that long for the lock)."""

    endpoint: EndpointOptions = field(default_factory=EndpointOptions)
    corr_limits_deg: tuple[float, ...] = (90.0,)
    approach_velocity_scale: float = 0.1
    approach_speed_m_s: float = 0.05
    following_deg: float = 1.0
    following_delay: int = 0
    hold_cycles: int = 25
    switch_interval_s: float = 1e-4
    priority: int = 0


@dataclass(frozen=True)
class DrivePlan:
    """What the confirmation shows: the measured and start poses (n,) rad, the approach
    and trajectory durations in s, the largest joint distance of the approach (rad)."""

    measured: F64
    start: F64
    approach_s: float
    trajectory_s: float
    max_distance_rad: float
    joint_names: tuple[str, ...]


@dataclass(frozen=True)
class DriveResult:
    reason: str
    fault: Violation | None
    report: dict[str, Any]
    path: Path


def _percentiles_us(values_ns: np.ndarray) -> dict[str, float]:
    if len(values_ns) == 0:
        return {"count": 0}
    us = values_ns.astype(np.float64) / 1e3
    p = np.percentile(us, [50, 99, 99.9])
    return {"count": len(us), "median_us": float(p[0]), "p99_us": float(p[1]),
            "p999_us": float(p[2]), "max_us": float(us.max())}


def late_cycles(delay: np.ndarray) -> int:
    """Late answers the robot counted over the run (the rise of its Delay counter)."""
    d = delay[delay >= 0]
    return int(max(0, d.max() - d.min())) if len(d) else 0


def loop_report(result: LoopResult, stats: LinkStats, cycle_s: float, n: int
                ) -> dict[str, Any]:
    """The report of one connection: counts, answer times, monitor events."""
    arrays = result.record.arrays(n)
    answer = arrays["answer_ns"]
    cycle_ns = cycle_s * 1e9
    return {
        "reason": result.reason,
        "fault": result.fault.message if result.fault else None,
        "fault_check": result.fault.check if result.fault else None,
        "fault_axis": result.fault.axis if result.fault else None,
        "at_rest": result.at_rest,
        "cycles": len(answer),
        "answer_time": _percentiles_us(answer),
        "late_cycles": late_cycles(arrays["delay"]),
        "resent": int(np.count_nonzero(arrays["resent"])),
        "held_up": {"times": result.record.ahead, "cycles": result.record.ahead_cycles},
        "slow_answers": int(np.count_nonzero(answer > cycle_ns)),
        "phases": {name: int(np.count_nonzero(arrays["phase"] == i))
                   for i, name in enumerate(PHASES)},
        "max_following_error_deg": float(np.degrees(result.max_following_error_rad)),
        "link": stats.to_dict(),
        "events": [{"cycle": e.cycle, "kind": e.kind, "axis": e.axis, "message": e.message}
                   for e in result.events],
    }


def save_record(session_dir: Path, result: LoopResult, report: dict[str, Any],
                joint_names: tuple[str, ...], *, source: str = "drive",
                approach_cycles: int = 0) -> Path:
    """Write the run's record into the session (drive.npz, then drive.toml);
    ``approach_cycles`` the commands fed ahead of the trajectory's first sample."""
    from hgcli.session.drive_record import save_drive_record, trajectory_cycle

    arrays = result.record.arrays(len(joint_names))
    return save_drive_record(
        session_dir, arrays, source=source, joint_names=joint_names,
        trajectory_cycle=trajectory_cycle(arrays["phase"], arrays["resent"], approach_cycles),
        report=_plain(report))


def _plain(value: Any) -> Any:
    """TOML has no null: drop None values."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def connection_monitors(robot: Any, zones: Any, opts: DriveOptions, aspos0: F64, *,
                        cartesian_m_s: float = 0.25
                        ) -> tuple[Limits, BoundaryMonitor, FollowingMonitor]:
    """The monitors of one connection: the limits (joint limits ∩ the declared correction
    window about ``aspos0`` (n,) rad, the pose at connection), the boundary started there,
    and the following monitor. Raises LiveError when the pose lies outside them."""
    lim = opts.corr_limits_deg
    window = corr_window(aspos0, lim if len(lim) > 1 else lim[0])
    limits = Limits.for_robot(robot, opts.endpoint.cycle_s, window=window,
                              cartesian_m_s=cartesian_m_s)
    boundary = BoundaryMonitor(robot, zones, limits)
    boundary.start(aspos0)
    following = FollowingMonitor(robot.joint_names, bound_rad=np.radians(opts.following_deg),
                                 delay_cycles=opts.following_delay)
    return limits, boundary, following


def dry_check(boundary: BoundaryMonitor, q0: F64, rows: F64) -> Violation | None:
    """Run commands (M, n) from rest at ``q0`` through ``boundary``; the first violation."""
    boundary.start(q0)
    for k in range(len(rows)):
        _, broke = boundary.enforce(rows[k])
        if broke is not None:
            return Violation(broke.check, broke.axis, f"command {k}: {broke.message}")
    return None


def plan_approach(robot: Any, zones: Any, measured: F64, start: F64, cycle_s: float,
                  velocity_scale: float, speed_m_s: float) -> F64:
    """The approach (M, n) from rest at ``measured`` to rest at ``start``: the command
    generator of ``guide`` with reduced joint speed and Cartesian limit (and a quarter of
    the acceleration and jerk)."""
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.trajectory import CommandGenerator

    cfg = GuideConfig(rate_hz=1.0 / cycle_s, velocity_scale=velocity_scale,
                      acceleration_scale=0.25, jerk_scale=0.25,
                      cartesian_speed_limit_m_s=speed_m_s)
    if float(np.max(np.abs(start - measured))) < 1e-9:
        return np.empty((0, robot.dof))
    gen = CommandGenerator(robot, cfg, measured, zones)
    gen.set_target(start)
    chunk = 250
    out: list[F64] = []
    pos, vel, acc = (np.empty((chunk, robot.dof)) for _ in range(3))
    limit = int(600.0 / cycle_s)          # ten minutes: something is wrong
    total = 0
    while True:
        done = gen.advance(chunk, pos, vel, acc, 0, until_rest=True)
        out.append(pos[:done].copy())
        total += done
        if not gen.moving:
            return np.concatenate(out)
        if total > limit:
            raise LiveError("the approach does not come to rest in 10 minutes")


def run_drive(session_dir: Path | str, opts: DriveOptions,
              confirm: Callable[[DrivePlan], bool],
              on_status: Callable[[str], None] | None = None) -> DriveResult:
    """Drive the session's trajectory on the robot at ``opts.endpoint``."""
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.zones import build_zones
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import load_trajectory
    from hgcli.session.store import load_manifest

    d = Path(session_dir)
    traj = load_trajectory(d)
    man = load_manifest(d)
    robot = load_robot(man.robot)
    cycle_s = opts.endpoint.cycle_s
    if abs(1.0 / traj.rate_hz - cycle_s) > CYCLE_TOL_S:
        raise LiveError(f"{d}: the trajectory runs at {traj.rate_hz:g} Hz but the RSI cycle is "
                        f"{cycle_s * 1e3:g} ms",
                        hint="guide the session with --rate matching the robot's cycle")
    if robot.dof != 6 or tuple(traj.joint_names) != robot.joint_names:
        raise LiveError(f"{d}: the trajectory's joints {list(traj.joint_names)} are not "
                        f"{robot.name}'s six axes")
    cfg = GuideConfig()
    zones = build_zones(robot, cfg.zone_margin_m)
    rows = np.ascontiguousarray(traj.position, np.float64)
    status = on_status or (lambda _line: None)
    # Compile and load the kernels now: a compile holds the interpreter lock for seconds,
    # which must not happen while the robot waits for answers.
    warm_limits = Limits.for_robot(robot, cycle_s)
    warm_q = np.clip(rows[0], robot.lower + 0.02, robot.upper - 0.02)
    dry_check(BoundaryMonitor(robot, zones, warm_limits), warm_q,
              plan_approach(robot, zones, warm_q, warm_q + 0.01, cycle_s,
                            opts.approach_velocity_scale, opts.approach_speed_m_s))
    FollowingMonitor(robot.joint_names).warm()
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(opts.switch_interval_s)
    # A full collection of a heap this size takes tens of milliseconds with the interpreter
    # lock held (the answering thread waits): collect now, then pause it while driving (the
    # loop makes no reference cycles).
    gc.collect()
    gc.freeze()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        with priority_raised(opts.priority):
            return _drive(d, opts, confirm, status, robot, zones, rows,
                          cfg.cartesian_speed_limit_m_s)
    finally:
        sys.setswitchinterval(old_switch)
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def _drive(d: Path, opts: DriveOptions, confirm: Callable[[DrivePlan], bool],
           status: Callable[[str], None], robot: Any, zones: Any, rows: F64,
           cartesian_m_s: float) -> DriveResult:
    cycle_s = opts.endpoint.cycle_s
    with RsiEndpoint(opts.endpoint) as endpoint:
        status(f"listening on {endpoint.address[0]}:{endpoint.address[1]}: start the RSI "
               "program on the robot")
        first, arrival = endpoint.connect()
        assert first.aspos is not None and first.aipos is not None
        aspos0 = np.radians(np.asarray(first.aspos, np.float64))
        measured = np.radians(np.asarray(first.aipos, np.float64))
        limits, boundary, following = connection_monitors(robot, zones, opts, aspos0,
                                                          cartesian_m_s=cartesian_m_s)
        feed = CommandFeed()
        loop = RsiLoop(endpoint, robot, boundary, following, feed, first, arrival,
                       hold_cycles=opts.hold_cycles)
        result_box: list[LoopResult] = []
        approach_cycles = 0
        errors: list[BaseException] = []

        # Waited for through an Event: a KeyboardInterrupt inside Thread.join can leave
        # the thread looking finished while it still runs.
        done = threading.Event()

        def serve() -> None:
            raise_priority(opts.priority)
            try:
                result_box.append(loop.run())
            except BaseException as err:   # surfaced below, after the thread ends
                errors.append(err)
            finally:
                done.set()

        def wait_done() -> None:
            while True:
                try:
                    if done.wait(0.1):
                        return
                except KeyboardInterrupt:
                    loop.request_stop("interrupted (Ctrl-C)")

        thread = threading.Thread(target=serve, name="rsi", daemon=True)
        thread.start()
        try:
            try:
                approach = plan_approach(robot, zones, aspos0, rows[0], cycle_s,
                                         opts.approach_velocity_scale, opts.approach_speed_m_s)
                commands = np.concatenate([approach, rows])
                approach_cycles = len(approach)
                refused = dry_check(BoundaryMonitor(robot, zones, limits), aspos0, commands)
                if refused is not None:
                    raise LiveError(f"the trajectory would break a limit, nothing moved: "
                                    f"{refused.message}",
                                    hint="check --corr-limits and the robot's pose")
                plan = DrivePlan(measured, rows[0], len(approach) * cycle_s,
                                 len(rows) * cycle_s,
                                 float(np.max(np.abs(rows[0] - aspos0))), robot.joint_names)
                if done.is_set():
                    raise LiveError("the robot stopped sending while the approach was planned")
                if not confirm(plan):
                    loop.request_stop("not confirmed")
                else:
                    feed.put(commands)
                    feed.finish()
                    feed.release()
                    status("moving: Ctrl-C brakes to rest")
            except LiveError as err:
                loop.request_stop(str(err))
                wait_done()
                raise
            wait_done()
        except KeyboardInterrupt:
            loop.request_stop("interrupted (Ctrl-C)")
            wait_done()
        if errors:
            raise LiveError(f"the RSI loop failed: {type(errors[0]).__name__}: "
                            f"{errors[0]}") from errors[0]
        result = result_box[0]
        report = loop_report(result, endpoint.stats, cycle_s, robot.dof)
    report["approach_cycles"] = approach_cycles
    path = save_record(d, result, report, robot.joint_names, approach_cycles=approach_cycles)
    return DriveResult(result.reason, result.fault, report, path)


def plan_lines(plan: DrivePlan) -> list[str]:
    """The confirmation's lines: where the robot is, where the trajectory starts."""
    def deg(q: F64) -> str:
        return ", ".join(f"{v:.2f}" for v in np.degrees(q))

    return [f"robot at      ({deg(plan.measured)}) deg",
            f"trajectory at ({deg(plan.start)}) deg",
            f"approach: {plan.approach_s:.1f} s (largest axis move "
            f"{np.degrees(plan.max_distance_rad):.2f} deg), then the trajectory: "
            f"{plan.trajectory_s:.1f} s"]


def report_lines(report: dict[str, Any], path: Path) -> list[str]:
    """A few lines for people: how it ended, answer times, late cycles, what was skipped."""
    at = report["answer_time"]
    link = report["link"]
    lines = [f"drive ended: {report['reason']} ({report['cycles']} cycles, "
             f"{'at rest' if report['at_rest'] else 'NOT at rest'})"]
    if at.get("count"):
        lines.append(f"answer time (receive to send): median {at['median_us']:.0f} us, p99 "
                     f"{at['p99_us']:.0f} us, p99.9 {at['p999_us']:.0f} us, max "
                     f"{at['max_us']:.0f} us")
    lines.append(f"late answers counted by the robot: {report['late_cycles']} (commands "
                 f"sent again: {report['resent']}); following error at most "
                 f"{report['max_following_error_deg']:.3f} deg")
    skipped = {k: link[k] for k in ("foreign", "malformed", "oversize", "no_ipoc", "bad_value",
                                    "no_aipos", "duplicate", "ipoc_backwards", "ipoc_jumps")
               if link[k]}
    if skipped:
        lines.append("packets: " + ", ".join(f"{k} {v}" for k, v in skipped.items()))
    lines += [f"event: {e['message']}" for e in report["events"]
              if e["kind"] not in ("at_rest",)][:10]
    lines.append(f"record: {path}")
    return lines
