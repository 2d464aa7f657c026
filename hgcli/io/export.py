"""``hgcli export``: a session's trajectory and scene as MCAP, rosbag2 or ROS 1 bags.

Before anything is written the trajectory is checked the way the controller will see it:
sampled at the controller's cycle (4 ms for KUKA RSI, or 12 ms), the position, velocity and
acceleration each cycle implies must stay within the robot's limits. A violation refuses the
export unless ``force``.
"""

from __future__ import annotations

import re
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hgcli.arrays import F64, I64
from hgcli.errors import ExportError
from hgcli.frames import invert
from hgcli.io.config import ExportConfig
from hgcli.io.messages import (
    CLEANED_CLOUD,
    SPATIAL_MESH_CLOUD,
    WORLD,
    CommandTopics,
    ExportScene,
    RosVersion,
    Stream,
    build_streams,
)
from hgcli.io.profiles import DriverProfile, resolve_profile
from hgcli.io.rosbag_export import Compression, Storage
from hgcli.robot.model import HAND_GUIDING_SPEED_M_S, RobotModel
from hgcli.session.artifacts import Trajectory, load_cleaned_cloud

Format = Literal["mcap", "rosbag2", "rosbag1"]
FORMATS: tuple[Format, ...] = ("mcap", "rosbag2", "rosbag1")
ROS_VERSION: dict[Format, RosVersion] = {"mcap": 2, "rosbag2": 2, "rosbag1": 1}
CYCLES_S = {"4ms": 0.004, "12ms": 0.012}
EXPORT_DIR = "exports"


# ---- the safety check ---------------------------------------------------------------------
@dataclass(frozen=True)
class Violation:
    """The worst excess of one kind on one joint: ``value`` against ``limit`` at ``t_ns``,
    in ``count`` controller cycles."""

    kind: str
    joint: str
    value: float
    limit: float
    t_ns: int
    count: int

    def describe(self) -> str:
        unit = {"position": "rad", "velocity": "rad/s", "acceleration": "rad/s²"}.get(
            self.kind, "")
        return (f"{self.joint} {self.kind} {self.value:.4g} {unit} beyond {self.limit:.4g} "
                f"at t = {self.t_ns / 1e9:.3f} s ({self.count} cycles)")


@dataclass(frozen=True)
class SafetyReport:
    """What the controller at ``cycle_s`` would execute, against the robot's limits."""

    cycle_s: float
    cycles: int
    violations: tuple[Violation, ...] = ()
    peak_ratio: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "cycle_s": self.cycle_s, "cycles": self.cycles,
                "peak_ratio": self.peak_ratio,
                "violations": [vars(v) for v in self.violations]}


def held_on_cycle(t_ns: I64, position: F64, cycle_s: float) -> tuple[I64, F64]:
    """The commands a controller ticking every ``cycle_s`` from the first sample holds:
    tick times (C,) and positions (C, n) (the latest command at or before each tick)."""
    cycle_ns = round(cycle_s * 1e9)
    ticks = np.arange(int(t_ns[0]), int(t_ns[-1]) + 1, cycle_ns, dtype=np.int64)
    idx = np.searchsorted(t_ns, ticks + 1000, side="right") - 1  # 1 µs clock slack
    return ticks, position[np.clip(idx, 0, len(t_ns) - 1)]


def check_trajectory(traj: Trajectory, robot: RobotModel, cycle_s: float,
                     tolerance: float = 1e-6) -> SafetyReport:
    """Check the trajectory as a controller at ``cycle_s`` executes it.

    Positions must lie within the joint range; the per-cycle velocity (first difference)
    and acceleration (second difference) of the held commands, and the trajectory's own
    velocity and acceleration, within the robot's limits. A difference quotient is a
    weighted mean of the true derivative, so a trajectory within its limits passes
    exactly; sampling that does not fit the cycle shows up as velocity spikes.
    """
    if tuple(traj.joint_names) != robot.joint_names:
        raise ExportError(f"the trajectory's joints ({', '.join(traj.joint_names)}) are not "
                          f"the robot's ({', '.join(robot.joint_names)})")
    t, q = np.asarray(traj.t_ns, np.int64), np.asarray(traj.position, np.float64)
    if len(t) < 2:
        raise ExportError("the trajectory has fewer than two samples: nothing to export",
                          hint="check the session's hands and run 'hgcli guide' again")
    found: list[Violation] = []
    names = robot.joint_names
    if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(q)):
        i = int(np.argmax(np.diff(t) <= 0)) if np.any(np.diff(t) <= 0) else 0
        found.append(Violation("time", "all", float(i), 0.0, int(t[min(i + 1, len(t) - 1)]),
                               1))
        return SafetyReport(cycle_s, 0, tuple(found))
    ticks, held = held_on_cycle(t, q, cycle_s)
    vel = np.diff(held, axis=0) / cycle_s
    acc = np.diff(held, n=2, axis=0) / cycle_s**2
    slack = 1.0 + tolerance
    checks: list[tuple[str, F64, I64, F64, F64]] = [
        ("position", held, ticks, robot.lower - 1e-9, robot.upper + 1e-9),
        ("velocity", vel, ticks[1:], -robot.max_velocity * slack, robot.max_velocity * slack),
        ("acceleration", acc, ticks[1:-1], -robot.max_acceleration * slack,
         robot.max_acceleration * slack),
        ("velocity", np.asarray(traj.velocity), t, -robot.max_velocity * slack,
         robot.max_velocity * slack),
        ("acceleration", np.asarray(traj.acceleration), t, -robot.max_acceleration * slack,
         robot.max_acceleration * slack),
    ]
    peak: dict[str, float] = {}
    worst: dict[tuple[str, str], Violation] = {}
    for kind, values, times, lo, hi in checks:
        if values.size == 0:
            continue
        if kind != "position":
            ratio = np.max(np.abs(values) / np.abs(hi), axis=0) * slack
            peak[kind] = max(peak.get(kind, 0.0), float(ratio.max()))
        bad = (values < lo) | (values > hi)
        for j in np.flatnonzero(bad.any(axis=0)):
            over = np.maximum(lo[j] - values[:, j], values[:, j] - hi[j])
            k = int(np.argmax(over))
            limit = float(hi[j] if values[k, j] > hi[j] else lo[j])
            v = Violation(kind, names[j], float(values[k, j]), limit, int(times[k]),
                          int(bad[:, j].sum()))
            key = (kind, names[j])
            if key not in worst or abs(v.value) > abs(worst[key].value):
                worst[key] = v
    found += sorted(worst.values(), key=lambda v: v.t_ns)
    return SafetyReport(cycle_s, len(ticks), tuple(found), peak)


def unsafe_speed(traj: Trajectory) -> str | None:
    """How the trajectory exceeds the hand-guiding speed, or None when it does not.

    Its recorded configuration (an ``--unsafe-speed`` run, or a limit above 0.25 m/s) and
    its recorded fastest link point both count: either means a person's hand was next to a
    robot moving faster than hand guiding allows."""
    limit = float(traj.config.get("cartesian_speed_limit_m_s", HAND_GUIDING_SPEED_M_S))
    fastest = float(traj.summary.get("safety", {}).get("max_link_speed_m_s", 0.0))
    if bool(traj.config.get("unsafe_speed")) or limit > HAND_GUIDING_SPEED_M_S:
        return (f"with --unsafe-speed: Cartesian limit {limit:g} m/s, above the "
                f"{HAND_GUIDING_SPEED_M_S:g} m/s of hand guiding")
    if fastest > HAND_GUIDING_SPEED_M_S * 1.001:
        return (f"at {fastest * 1e3:.0f} mm/s, above the {HAND_GUIDING_SPEED_M_S * 1e3:.0f} "
                "mm/s of hand guiding")
    return None


def refuse(report: SafetyReport) -> ExportError:
    first = report.violations[0]
    more = len(report.violations) - 1
    tail = f" (and {more} more)" if more else ""
    return ExportError(f"the trajectory breaks the robot's limits on a "
                       f"{report.cycle_s * 1e3:g} ms controller: {first.describe()}{tail}",
                       hint="run 'hgcli guide' again with the controller's rate, or pass "
                            "--force to export anyway")


# ---- times --------------------------------------------------------------------------------
def parse_start_time(text: str) -> int:
    """Nanoseconds since the epoch from an integer (ns) or an ISO 8601 time (UTC if no zone)."""
    s = text.strip()
    if re.fullmatch(r"[+-]?\d+", s):
        return int(s)
    try:
        stamp = datetime.fromisoformat(s.replace("Z", "+00:00"))
    except ValueError:
        raise ExportError(f"--start-time {text!r}: not nanoseconds nor an ISO 8601 time",
                          hint="e.g. 1700000000000000000 or 2026-12-14T09:30:00Z") from None
    if stamp.tzinfo is None:
        from datetime import UTC

        stamp = stamp.replace(tzinfo=UTC)
    return round(stamp.timestamp() * 1e6) * 1000


def default_start_ns(clock_origin_ns: int | None) -> int:
    """Where the export's clock starts without ``--start-time``: the recording's own
    wall-clock start when the session knows it, else now. Never 0: ROS 1's player skips
    every message stamped before (0 s, 1 ns), the latched ones with them."""
    if clock_origin_ns is not None and clock_origin_ns > 0:
        return clock_origin_ns
    return time.time_ns()


# ---- the scene ----------------------------------------------------------------------------
def fixed_joints(robot: RobotModel) -> list[tuple[str, str, F64]]:
    """(parent, child, child2parent) of every fixed URDF joint between links of the robot."""
    try:
        root = ET.parse(robot.urdf_path).getroot()
    except (OSError, ET.ParseError) as err:
        raise ExportError(f"{robot.urdf_path}: cannot read the URDF ({err})") from None
    zero = robot.link_poses(np.zeros(robot.dof))
    out = []
    for joint in root.iter("joint"):
        if joint.get("type") != "fixed":
            continue
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            continue
        p, c = parent.get("link", ""), child.get("link", "")
        if p in zero and c in zero:
            out.append((p, c, invert(zero[p]) @ zero[c]))
    return out


def decimate(t_ns: I64, rate_hz: float) -> I64:
    """Indices of samples at most ``rate_hz`` apart (always the first and the last)."""
    step = max(1, round(1e9 / rate_hz / max(float(np.median(np.diff(t_ns))), 1.0)))
    idx = np.arange(0, len(t_ns), step)
    if idx[-1] != len(t_ns) - 1:
        idx = np.append(idx, len(t_ns) - 1)
    return idx


def control_points(positions: F64, control_point: str) -> F64:
    """The point of each hand that drives guidance (H, 2, 3), from joints (H, 2, 26, 3)."""
    from hgcli.session.model import INDEX_TIP, PALM, THUMB_TIP

    if control_point == "index_tip":
        return positions[:, :, INDEX_TIP]
    if control_point == "pinch":
        return 0.5 * (positions[:, :, THUMB_TIP] + positions[:, :, INDEX_TIP])
    return positions[:, :, PALM]


def build_scene(session_dir: Path, traj: Trajectory, robot: RobotModel, base2world: F64,
                start_ns: int, cfg: ExportConfig, joint_names: Sequence[str] | None = None,
                urdf: str | None = None) -> ExportScene:
    """Everything a bag holds, in ROS frames and on the export clock (recording + start);
    ``joint_names`` and ``urdf`` as the driver names them (default: the URDF's own)."""
    from hgcli.session.store import load_session

    t = np.asarray(traj.t_ns, np.int64) + start_ns
    q = np.asarray(traj.position, np.float64)
    tf_idx = decimate(t, cfg.tf_rate_hz)
    poses = robot.link_poses(q[tf_idx])
    pairs = tuple((j.parent, j.child) for j in robot.joints)
    moving = np.stack([invert(poses[p]) @ poses[c] for p, c in pairs], axis=1)
    static = [(WORLD, robot.base_link, base2world), *fixed_joints(robot)]
    session = load_session(session_dir)
    clouds: list[tuple[str, F64]] = []
    if cfg.clouds:
        clouds.append((SPATIAL_MESH_CLOUD, session.mesh.vertices))
        cleaned = load_cleaned_cloud(session_dir)
        if cleaned is not None:
            clouds.append((CLEANED_CLOUD, cleaned))
    hands = session.hands
    positions = np.asarray(hands.position, np.float64)
    rate = traj.rate_hz
    scene = ExportScene(
        joint_names=tuple(joint_names or traj.joint_names), t_ns=t, position=q,
        velocity=np.asarray(traj.velocity, np.float64),
        acceleration=np.asarray(traj.acceleration, np.float64),
        moving_tf=pairs, moving_transforms=moving, tf_t_ns=t[tf_idx], static_tf=tuple(static),
        urdf=urdf if urdf is not None else robot.urdf_path.read_text(encoding="utf-8"),
        clouds=tuple(clouds),
        chunk=max(1, round(cfg.command_chunk_s * rate)),
        horizon=max(1, round(cfg.command_horizon_s * rate)),
        commands_on_receipt=cfg.commands_on_receipt,
    )
    if cfg.hands and len(hands):
        from dataclasses import replace

        point = str(traj.config.get("control_point", "palm"))
        scene = replace(scene, hand_t_ns=np.asarray(hands.t_ns, np.int64) + start_ns,
                        hand_positions=positions, hand_tracked=np.asarray(hands.tracked),
                        control_points=control_points(positions, point))
    return scene


# ---- the command ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ExportResult:
    """One written output: where, what it holds, and how long it took."""

    format: Format
    path: Path
    target: str
    topics: dict[str, dict[str, Any]]
    bytes: int
    seconds: float
    package: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"format": self.format, "path": str(self.path), "target": self.target,
                "topics": self.topics, "bytes": self.bytes, "seconds": self.seconds,
                "package": str(self.package) if self.package else None}


@dataclass(frozen=True)
class ExportReport:
    """Every output of one export, and the safety check they passed (or were forced past)."""

    session: Path
    safety: SafetyReport
    forced: bool
    results: tuple[ExportResult, ...]
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {"session": str(self.session), "safety": self.safety.to_dict(),
                "forced": self.forced, "outputs": [r.to_dict() for r in self.results],
                "seconds": self.seconds}


def default_path(session_dir: Path, name: str, fmt: Format) -> Path:
    stem = {"mcap": f"{name}.mcap", "rosbag2": f"{name}_rosbag2", "rosbag1": f"{name}.bag"}
    return session_dir / EXPORT_DIR / stem[fmt]


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def write_format(streams: Sequence[Stream], fmt: Format, path: Path,
                 storage: Storage = "mcap", session_dir: Path | None = None,
                 distro: str = "jazzy", compression: Compression = "lz4") -> Path:
    """Write already-serialized streams in one format (ROS 2 streams for mcap/rosbag2).

    With ``session_dir`` an MCAP also carries the canonical session as attachments.
    """
    from hgcli.io.mcap_export import SESSION_PREFIX, session_attachments, write_mcap
    from hgcli.io.rosbag_export import write_rosbag1, write_rosbag2

    if fmt == "mcap":
        if session_dir is None:
            return write_mcap(streams, path, distro=distro)
        from hgcli import __version__
        from hgcli.session.model import SCHEMA_VERSION

        meta = {"session_schema_version": str(SCHEMA_VERSION), "hgcli_version": __version__,
                "session_prefix": SESSION_PREFIX}
        return write_mcap(streams, path, attachments=session_attachments(session_dir),
                          metadata=meta, distro=distro)
    if fmt == "rosbag2":
        return write_rosbag2(streams, path, storage, distro)
    return write_rosbag1(streams, path, compression)


def export_session(
    session_dir: Path | str,
    formats: Sequence[Format],
    *,
    target: str | None = None,
    out: Path | str | None = None,
    start_ns: int | None = None,
    cycle_s: float | None = None,
    force: bool = False,
    storage: Storage = "mcap",
    compression: Compression = "lz4",
    cfg: ExportConfig | None = None,
    robot: RobotModel | None = None,
    measured: bool = False,
) -> ExportReport:
    """Check the session's trajectory and write it in each of ``formats``.

    ``out`` is the output path when one format is asked (default:
    ``SESSION/exports/<name>.mcap``, ``<name>_rosbag2/``, ``<name>.bag``) or a folder for
    several. ``target`` names the driver profile (:mod:`hgcli.io.profiles`; default by
    the format's ROS version), whose cycle the check runs at unless ``cycle_s``.
    ``start_ns`` puts the recording's first instant on the wall clock (default: the
    session's own clock origin, else now). Beside each bag the robot's meshes are written
    as a ROS package (:mod:`hgcli.io.description`). With ``measured`` the joints the robot
    reported in the session's drive record go to ``/measured/joint_states`` as well
    (:func:`measured_joints`).
    """
    from hgcli.io.description import build_description, write_description_package
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import load_registration, load_trajectory
    from hgcli.session.store import load_manifest

    t_start = time.perf_counter()
    cfg = cfg or ExportConfig()
    d = Path(session_dir)
    manifest = load_manifest(d)
    traj = load_trajectory(d)
    model = robot if robot is not None else load_robot(manifest.robot)
    # every profile is resolved and checked against the robot before anything is written
    profiles = {fmt: resolve_profile(target, ROS_VERSION[fmt]) for fmt in formats}
    names = {fmt: p.joint_names(model.joint_names) for fmt, p in profiles.items()}
    base2world = (load_registration(d).robot_base2world if (d / "registration.toml").exists()
                  else traj.robot_base2world)
    first = next(iter(profiles.values()), None)
    check_cycle = cycle_s if cycle_s is not None else (first.cycle_s if first else 0.004)
    report = check_trajectory(traj, model, check_cycle, cfg.limit_tolerance)
    if not report.ok and not force:
        raise refuse(report)
    over = unsafe_speed(traj)
    if over is not None and not force:
        raise ExportError(f"the trajectory was guided {over}",
                          hint="guide it again within the limit, or pass --force to export "
                               "it anyway")
    start = start_ns if start_ns is not None else default_start_ns(manifest.clock_origin_ns)
    if start + int(traj.t_ns[0]) < 0:
        raise ExportError(f"--start-time {start} puts messages before 1970",
                          hint="pass a later --start-time")
    robot_joints = measured_joints(d, model, traj, start) if measured else None
    streams: dict[str, list[Stream]] = {}
    results = []
    for fmt in formats:
        t0 = time.perf_counter()
        profile = profiles[fmt]
        mapping = dict(zip(model.joint_names, names[fmt], strict=True))
        desc = build_description(model, mapping, profile.package_name(model.name))
        if profile.name not in streams:  # mcap and rosbag2 share their serialized messages
            scene = build_scene(d, traj, model, base2world, start, cfg, names[fmt], desc.urdf)
            if robot_joints is not None:
                from dataclasses import replace

                scene = replace(scene, measured_t_ns=robot_joints[0],
                                measured_position=robot_joints[1])
            streams[profile.name] = build_streams(scene, profile.ros_version,
                                                  command_topics(profile))
        if out is None:
            path = default_path(d, manifest.name, fmt)
        elif len(formats) == 1:
            path = Path(out)
        else:
            path = Path(out) / default_path(d, manifest.name, fmt).name
        write_format(streams[profile.name], fmt, path, storage, session_dir=d,
                     distro=profile.distro, compression=compression)
        focus = base2world[:3, :3] @ np.array([0.5, 0.0, 0.5]) + base2world[:3, 3]
        package = write_description_package(path.parent, desc, model.name,
                                            (float(focus[0]), float(focus[1]),
                                             float(focus[2])))
        topics = {s.topic: {"type": s.msgtype, "count": len(s), "latched": s.latched}
                  for s in streams[profile.name]}
        results.append(ExportResult(fmt, path, profile.name, topics, _size(path),
                                    time.perf_counter() - t0, package))
    return ExportReport(d, report, force and not report.ok, tuple(results),
                        time.perf_counter() - t_start)


def measured_joints(session_dir: Path, robot: RobotModel, traj: Trajectory,
                    start_ns: int) -> tuple[I64, F64]:
    """The joints the robot reported (AIPos) at each of its cycles, on the export clock:
    times (R,) int64 ns and positions (R, n) rad, cycles without AIPos left out.

    Raises ExportError when the session has no drive record or one for other joints."""
    from hgcli.session.drive_record import load_drive_record

    record = load_drive_record(session_dir)
    if record is None:
        raise ExportError(f"{session_dir}: --measured, but the session has no drive record "
                          "(drive.toml)", hint="drive it on the robot or rsi-sim first "
                          "('hgcli drive' or 'hgcli guide --realtime --rsi'), or leave out "
                          "--measured")
    if record.joint_names != robot.joint_names:
        raise ExportError(f"{session_dir}: the drive record's joints "
                          f"({', '.join(record.joint_names)}) are not the robot's "
                          f"({', '.join(robot.joint_names)})", hint="drive the session again")
    ok = record.has_measured()
    t = record.on_trajectory_clock(int(traj.t_ns[0]))[ok] + start_ns
    return t, record.measured[ok]


def command_topics(profile: DriverProfile) -> CommandTopics:
    return CommandTopics(profile.trajectory_topic, profile.forward_topic,
                         profile.zero_end_velocity)


def submit_exports(pool: Any, session_dir: Path | str, formats: Sequence[Format], *,
                   out: Path | str | None = None, **options: Any) -> list[Any]:
    """Start the exports on ``pool`` (an Executor of processes), one task per ROS version:
    the writers spend their time in Python per message, so separate processes are what
    makes them use every core, and formats of one ROS version share their serialization.

    ``out`` as for :func:`export_session`. Returns the futures.
    """
    d = Path(session_dir)
    if options.get("start_ns") is None:
        from hgcli.session.store import load_manifest

        # one clock for every format, even when "now" is read in separate processes
        options["start_ns"] = default_start_ns(load_manifest(d).clock_origin_ns)
    groups: dict[RosVersion, list[Format]] = {}
    for fmt in formats:
        groups.setdefault(ROS_VERSION[fmt], []).append(fmt)
    futures = []
    for group in groups.values():
        target = out
        if out is not None and len(formats) > 1 and len(group) == 1:
            from hgcli.session.store import load_manifest

            # ``out`` is a folder here, but a lone format would read it as its file
            target = Path(out) / default_path(d, load_manifest(d).name, group[0]).name
        futures.append(pool.submit(export_session, d, group, out=target, **options))
    return futures


def combine_reports(reports: Sequence[ExportReport], seconds: float) -> ExportReport:
    """One report from per-format exports of the same session (the same safety check)."""
    first = reports[0]
    return ExportReport(first.session, first.safety, first.forced,
                        tuple(r for rep in reports for r in rep.results), seconds)


def export_parallel(session_dir: Path | str, formats: Sequence[Format], workers: int,
                    **options: Any) -> ExportReport:
    """:func:`export_session` with each format written in its own process."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=min(workers, len(formats)),
                             mp_context=mp.get_context("spawn")) as pool:
        futures = submit_exports(pool, session_dir, formats, **options)
        reports = [f.result() for f in futures]
    return combine_reports(reports, time.perf_counter() - t0)
