"""``hgcli replay``: a session and its results as a rerun recording (.rrd or a live viewer).

On the recording's time line (``time``, seconds from the first sample): the spatial mesh and
the cleaned cloud; the registration (seed, result, ground truth when known, residuals
coloured by distance); the robot, its link meshes logged once and moved by per-link
transforms; both hands as skeletons with the control point; the zones, the engaged one
highlighted; joint angles, velocities and limits as plots; events as a text log; and a
blueprint that lays it out. A session run on a robot (``drive``, ``guide --rsi``) adds its
record: per joint what was commanded against what the robot measured and the following
error, at the robot's cycle, and a second robot posed at the measured joints. Everything
that changes over time is sent column-wise (``send_columns``): one ``rr.log`` call costs
70-170 µs, a column of 36,000 rows a few ms.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64, I64
from hgcli.errors import ReplayError
from hgcli.io.config import ReplayConfig
from hgcli.io.skeleton import BONE_INDEX
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import Registration, Trajectory
from hgcli.session.drive_record import DriveRecord

TIMELINE = "time"
REPLAY_FILE = "replay.rrd"
HAND_COLORS = ((60, 150, 255), (255, 130, 30))
LINK_COLOR = (240, 120, 20, 255)
MEASURED_COLOR = (60, 140, 255, 150)
FULL_DISK_HINT = ("the disk may be full: free some space, or write elsewhere with --save, "
                  "and replay again; nothing was kept")
FLUSH_TIMEOUT_S = 120.0   # rerun's flush can wait forever on a sink that died
ZONE_IDLE = (120, 200, 255, 40)
ZONE_ENGAGED = (255, 60, 60, 110)
EVENT_LEVELS = {"engage": "INFO", "resume": "INFO", "release": "INFO", "limit_reached": "WARN",
                "speed_limited": "WARN",
                "tracking_lost": "WARN", "glitch": "WARN", "watchdog_stop": "ERROR",
                "collision_slowdown": "WARN", "collision_stop": "ERROR"}


@dataclass(frozen=True)
class ReplayResult:
    """What was logged: the .rrd path (None when only streamed), timing, and per entity the
    rows on the time line (0: logged once, static)."""

    path: Path | None
    connect: str | None
    spawned: bool
    rows: dict[str, int]
    warnings: tuple[str, ...] = ()
    seconds: dict[str, float] = field(default_factory=dict)
    bytes: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path) if self.path else None, "connect": self.connect,
                "spawned": self.spawned, "rows": self.rows, "warnings": list(self.warnings),
                "seconds": self.seconds, "bytes": self.bytes}


def _since(t_ns: I64, t0: int) -> I64:
    """Times relative to the recording's start, ns (the name says what the time line shows)."""
    out: I64 = np.asarray(t_ns, np.int64) - t0
    return out


def blueprint(drive: bool = False) -> Any:
    """The 3D scene on the left; joint angles, velocities and the event log on the right
    (with ``drive``, commanded against measured and the following error too)."""
    import rerun.blueprint as rrb

    views = [rrb.TimeSeriesView(origin="plots/position", name="joint angles (rad)"),
             rrb.TimeSeriesView(origin="plots/velocity", name="joint velocities (rad/s)")]
    if drive:
        views += [rrb.TimeSeriesView(origin="plots/drive", name="commanded vs measured (rad)"),
                  rrb.TimeSeriesView(origin="plots/following_error",
                                     name="following error (rad)")]
    views.append(rrb.TextLogView(origin="events", name="events"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="cell"),
            rrb.Vertical(*views, row_shares=[2] * (len(views) - 1) + [1]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="expanded"),
        collapse_panels=False,
    )


class _Logger:
    """One recording stream and the row counts of what went into it."""

    def __init__(self, rec: Any) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.rows: dict[str, int] = {}

    def static(self, path: str, *archetypes: Any) -> None:
        for a in archetypes:
            self.rec.log(path, a, static=True)
        self.rows.setdefault(path, 0)

    def columns(self, path: str, t_ns: I64, columns: Any) -> None:
        """Rows at times ``t_ns`` (ns from the recording's start, exact on the time line)."""
        if len(t_ns) == 0:
            return
        stamps = np.asarray(t_ns, np.int64).astype("timedelta64[ns]")
        self.rr.send_columns(path, indexes=[self.rr.TimeColumn(TIMELINE, duration=stamps)],
                             columns=columns, recording=self.rec)
        self.rows[path] = self.rows.get(path, 0) + len(t_ns)


def _mesh(log: _Logger, session_mesh: Any) -> None:
    rr = log.rr
    log.static("world/spatial_mesh", rr.Mesh3D(
        vertex_positions=np.asarray(session_mesh.vertices, np.float32),
        triangle_indices=np.asarray(session_mesh.faces, np.uint32),
        albedo_factor=(170, 170, 170, 255)))


def colour_by_distance(d: F64, full_m: float = 0.02) -> NDArray[np.uint8]:
    """Green at 0 through yellow to red at ``full_m`` and beyond (RGB uint8)."""
    x = np.clip(d / full_m, 0.0, 1.0)
    rgb = np.stack([np.clip(2 * x, 0, 1), np.clip(2 * (1 - x), 0, 1), np.zeros_like(x)], -1)
    out: NDArray[np.uint8] = (rgb * 255).astype(np.uint8)
    return out


def _registration(log: _Logger, robot: RobotModel, manifest: Any, reg: Registration | None,
                  truth: F64 | None, scene_points: F64, cfg: ReplayConfig) -> None:
    """Seed, result and ground-truth frames; scene points near the robot coloured by their
    distance to the robot's surface at the registered pose."""
    from scipy.spatial import cKDTree

    from hgcli.frames import matrix_to_quat_xyzw
    from hgcli.robot.meshes import sample_surface

    rr = log.rr
    poses = {"seed": manifest.seed_base2world}
    if reg is not None:
        poses["result"] = reg.robot_base2world
    if truth is not None:
        poses["ground_truth"] = truth
    for name, pose in poses.items():
        log.static(f"world/registration/{name}",
                   rr.Transform3D(translation=pose[:3, 3],
                                  quaternion=matrix_to_quat_xyzw(pose[:3, :3])),
                   rr.TransformAxes3D(axis_length=0.3))
    if reg is None or len(scene_points) == 0:
        return
    base = reg.robot_base2world
    near = scene_points[np.linalg.norm(scene_points - base[:3, 3], axis=1) < cfg.crop_radius_m]
    if len(near) > cfg.max_residual_points:
        pick = np.random.default_rng(0).choice(len(near), cfg.max_residual_points,
                                               replace=False)
        near = near[pick]
    if len(near) == 0:
        return
    surface, _, _ = sample_surface(robot, np.asarray(manifest.joints_at_seed), 30_000,
                                   base2world=base, kind="collision")
    dist, _ = cKDTree(surface).query(near, workers=2)
    close = dist < 0.1  # farther points are the cell, not residuals of the robot
    log.static("world/registration/residuals", rr.Points3D(
        near[close], colors=colour_by_distance(dist[close]), radii=0.003))


def _robot(log: _Logger, robot: RobotModel, traj: Trajectory, base2world: F64, t0: int,
           cfg: ReplayConfig) -> tuple[I64, dict[str, F64]]:
    """Link meshes once, per-link link2world transforms at most at ``robot_rate_hz``."""
    from hgcli.frames import matrix_to_quat_xyzw
    from hgcli.io.export import decimate
    from hgcli.robot.meshes import link_meshes

    rr = log.rr
    for name, mesh in link_meshes(robot, "visual").items():
        log.static(f"world/robot/{name}", rr.Mesh3D(
            vertex_positions=np.asarray(mesh.vertices, np.float32),
            triangle_indices=np.asarray(mesh.faces, np.uint32),
            vertex_normals=np.asarray(mesh.vertex_normals, np.float32),
            albedo_factor=LINK_COLOR))
    idx = decimate(np.asarray(traj.t_ns, np.int64), cfg.robot_rate_hz)
    t_rel = _since(traj.t_ns[idx], t0)
    poses = robot.link_poses(np.asarray(traj.position)[idx])
    world = {}
    for name, pose in poses.items():
        p = base2world @ pose
        world[name] = p
        log.columns(f"world/robot/{name}", t_rel, rr.Transform3D.columns(
            translation=p[:, :3, 3], quaternion=matrix_to_quat_xyzw(p[:, :3, :3])))
    return idx, world


def _zones(log: _Logger, robot: RobotModel, traj: Trajectory, t0: int) -> None:
    """Each link's zone (its hull pushed out by the margin) under its link, coloured by
    engagement: changes only, so a zone logs a row when a hand takes or leaves it."""
    from hgcli.robot.meshes import link_meshes

    rr = log.rr
    margin = float(traj.config.get("zone_margin_m", 0.04))
    names = list(traj.link_names)
    engaged_any = np.asarray(traj.frame_link)
    t_rel = _since(traj.frame_t_ns, t0)
    for name, mesh in link_meshes(robot, "collision").items():
        if name not in names or robot.link_segment.get(name, 0) == 0:
            continue  # the base does not move: it has no zone
        hull = mesh.convex_hull
        verts = np.asarray(hull.vertices) + margin * np.asarray(hull.vertex_normals)
        path = f"world/robot/{name}/zone"
        log.static(path, rr.Mesh3D(vertex_positions=verts.astype(np.float32),
                                   triangle_indices=np.asarray(hull.faces, np.uint32),
                                   albedo_factor=ZONE_IDLE))
        if len(t_rel) == 0:
            continue
        on = (engaged_any == names.index(name)).any(axis=1)
        change = np.flatnonzero(np.diff(on.astype(np.int8), prepend=0) != 0)
        colours = np.where(on[change, None], np.array(ZONE_ENGAGED), np.array(ZONE_IDLE))
        log.columns(path, t_rel[change], rr.Mesh3D.columns(
            albedo_factor=colours.astype(np.uint8)))


def _hands(log: _Logger, hands: Any, control_point: str, t0: int) -> None:
    """Per hand: 26 joints, 25 bones, the control point; an untracked frame logs none."""
    from hgcli.io.export import control_points

    rr = log.rr
    pos = np.asarray(hands.position, np.float32)
    tracked = np.asarray(hands.tracked)
    ctrl = control_points(pos.astype(np.float64), control_point)
    t_rel = _since(hands.t_ns, t0)
    for h, side in enumerate(("left", "right")):
        ok = tracked[:, h]
        joints = pos[ok, h]
        colour = HAND_COLORS[h]
        log.columns(f"world/hands/{side}/joints", t_rel, rr.Points3D.columns(
            positions=joints.reshape(-1, 3)).partition(np.where(ok, 26, 0)))
        bones = joints[:, BONE_INDEX]  # (T, 25, 2, 3)
        log.columns(f"world/hands/{side}/bones", t_rel, rr.LineStrips3D.columns(
            strips=bones.reshape(-1, 2, 3)).partition(np.where(ok, len(BONE_INDEX), 0)))
        log.columns(f"world/hands/{side}/control", t_rel, rr.Points3D.columns(
            positions=ctrl[ok, h]).partition(ok.astype(np.int64)))
        log.static(f"world/hands/{side}/joints", rr.Points3D.from_fields(
            colors=[colour], radii=[0.006]))
        log.static(f"world/hands/{side}/bones", rr.LineStrips3D.from_fields(
            colors=[colour], radii=[0.002]))
        log.static(f"world/hands/{side}/control", rr.Points3D.from_fields(
            colors=[(255, 255, 255)], radii=[0.015]))


def _plots(log: _Logger, robot: RobotModel, traj: Trajectory, t0: int) -> None:
    """Joint angles and velocities at the controller rate, limits as flat lines."""
    rr = log.rr
    t_rel = _since(traj.t_ns, t0)
    ends = t_rel[[0, -1]]
    for j, name in enumerate(traj.joint_names):
        for kind, values, lo, hi in (
            ("position", traj.position, robot.lower, robot.upper),
            ("velocity", traj.velocity, -robot.max_velocity, robot.max_velocity),
        ):
            log.columns(f"plots/{kind}/{name}", t_rel,
                        rr.Scalars.columns(scalars=np.asarray(values)[:, j]))
            log.static(f"plots/{kind}/{name}", rr.SeriesLines(names=name, widths=1.5))
            for bound, value in (("lower", lo[j]), ("upper", hi[j])):
                path = f"plots/{kind}/limits/{name}_{bound}"
                log.columns(path, ends, rr.Scalars.columns(scalars=[value, value]))
                log.static(path, rr.SeriesLines(names=f"{name} {bound}", widths=0.5,
                                                colors=(150, 150, 150)))


def _events(log: _Logger, traj: Trajectory, t0: int) -> None:
    rr = log.rr
    if not traj.events:
        return
    t_rel = _since(np.array([e.t_ns for e in traj.events], np.int64), t0)
    order = np.argsort(t_rel, kind="stable")
    texts = []
    for e in traj.events:
        who = (f" {('left', 'right')[e.hand]} hand" if e.hand in (0, 1) else "")
        where = f" on {e.link}" if e.link else ""
        texts.append(f"{e.kind}{who}{where}{': ' + e.detail if e.detail else ''}")
    levels = [EVENT_LEVELS.get(e.kind, "INFO") for e in traj.events]
    log.columns("events", t_rel[order], rr.TextLog.columns(
        text=[texts[i] for i in order], level=[levels[i] for i in order]))


def _drive(log: _Logger, robot: RobotModel, record: DriveRecord, t_rel: I64, base2world: F64,
           cfg: ReplayConfig) -> None:
    """The robot's record at its cycle: per joint the command sent and the AIPos received
    (``plots/drive/{commanded,measured}/<joint>``), the following error
    (``plots/following_error/<joint>``), a robot at the measured joints (``world/measured``)
    and the monitor events; cycles without AIPos log no measured row."""
    from hgcli.frames import matrix_to_quat_xyzw
    from hgcli.io.export import decimate
    from hgcli.robot.meshes import link_meshes

    rr = log.rr
    ok = record.has_measured()
    error = record.following_error()
    has_error = np.all(np.isfinite(error), axis=1)
    for j, name in enumerate(record.joint_names):
        for kind, rows, values in (("drive/commanded", slice(None), record.command),
                                   ("drive/measured", ok, record.measured),
                                   ("following_error", has_error, error)):
            path = f"plots/{kind}/{name}"
            log.columns(path, t_rel[rows], rr.Scalars.columns(scalars=values[rows, j]))
            label = name if kind == "following_error" else f"{name} {kind.split('/')[1]}"
            log.static(path, rr.SeriesLines(names=label, widths=1.0 if "measured" in kind
                                            else 1.5))
    for name, mesh in link_meshes(robot, "visual").items():
        log.static(f"world/measured/{name}", rr.Mesh3D(
            vertex_positions=np.asarray(mesh.vertices, np.float32),
            triangle_indices=np.asarray(mesh.faces, np.uint32),
            vertex_normals=np.asarray(mesh.vertex_normals, np.float32),
            albedo_factor=MEASURED_COLOR))
    cycles = np.flatnonzero(ok)
    if len(cycles):
        cycles = cycles[decimate(t_rel[cycles], cfg.robot_rate_hz)] if len(cycles) > 1 \
            else cycles
        poses = robot.link_poses(record.measured[cycles])
        for name, pose in poses.items():
            p = base2world @ pose
            log.columns(f"world/measured/{name}", t_rel[cycles], rr.Transform3D.columns(
                translation=p[:, :3, 3], quaternion=matrix_to_quat_xyzw(p[:, :3, :3])))
    events = [e for e in record.report.get("events", [])
              if 0 <= int(e.get("cycle", -1)) < len(record)]
    if events:
        at = t_rel[[int(e["cycle"]) for e in events]]
        order = np.argsort(at, kind="stable")
        log.columns("events/robot", at[order], rr.TextLog.columns(
            text=[f"robot: {events[i].get('message', events[i].get('kind', ''))}"
                  for i in order],
            level=["INFO" if events[i].get("kind") in ("at_rest", "stop", "brake")
                   else "WARN" for i in order]))


def _cleaned_cloud(session_mesh: Any, robot: RobotModel, manifest: Any,
                   reg: Registration) -> F64:
    """The scene cloud registration worked on, recomputed with its configuration (for a
    registration that did not keep it)."""
    from hgcli.config import section_from_mapping
    from hgcli.registration.config import RegisterConfig
    from hgcli.registration.pipeline import prepare
    from hgcli.registration.prepared import Timer

    cfg = section_from_mapping(RegisterConfig, dict(reg.config), "register")
    prep = prepare(session_mesh, robot, np.asarray(manifest.joints_at_seed),
                   manifest.seed_base2world, cfg, Timer())
    return np.asarray(prep.scene.points, np.float64)


def replay_session(session_dir: Path | str, *, save: Path | str | None = None,
                   connect: str | None = None, spawn: bool = False,
                   cfg: ReplayConfig | None = None, robot: RobotModel | None = None,
                   require_trajectory: bool = False) -> ReplayResult:
    """Log a session and every result it holds into rerun.

    ``save`` writes an .rrd (atomically); ``connect`` streams to a viewer at a gRPC URL
    (``rerun+http://host:9876/proxy``); ``spawn`` starts a local viewer. With none of them
    the .rrd goes to ``SESSION/replay.rrd``. Missing results (no registration, no
    trajectory) are left out with a warning, unless ``require_trajectory``.
    """
    import rerun as rr

    from hgcli.atomic import atomic_path
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import (
        load_cleaned_cloud,
        load_ground_truth,
        load_registration,
        load_trajectory,
    )
    from hgcli.session.drive_record import load_drive_record
    from hgcli.session.store import load_session

    cfg = cfg or ReplayConfig()
    d = Path(session_dir)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    session = load_session(d)
    manifest = session.manifest
    model = robot if robot is not None else load_robot(manifest.robot)
    warnings: list[str] = []
    reg = load_registration(d) if (d / "registration.toml").exists() else None
    if reg is None:
        warnings.append("no registration: the robot is shown at the seed pose")
    traj: Trajectory | None = None
    if (d / "trajectory.toml").exists() or require_trajectory:
        traj = load_trajectory(d)
    else:
        warnings.append("no trajectory: the robot is not animated")
    truth = load_ground_truth(d)
    record = load_drive_record(d)
    if record is not None and record.joint_names != model.joint_names:
        warnings.append(f"the robot record's joints {list(record.joint_names)} are not the "
                        "robot's: not shown")
        record = None
    timings["load"] = time.perf_counter() - t_start
    if save is None and connect is None and not spawn:
        save = d / REPLAY_FILE

    rec = rr.RecordingStream("hgcli", recording_id=f"{manifest.name}")
    t0 = int(session.hands.t_ns[0]) if len(session.hands) else 0
    if traj is not None:
        t0 = min(t0, int(traj.t_ns[0]))
    robot_t: I64 | None = None
    if record is not None and len(record):
        robot_t = record.on_trajectory_clock(int(traj.t_ns[0]) if traj is not None else t0)
        t0 = min(t0, int(robot_t.min()))

    def log_all() -> dict[str, int]:
        log = _Logger(rec)
        log.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        step = time.perf_counter()
        if cfg.mesh:
            _mesh(log, session.mesh)
        cloud = np.asarray(session.mesh.vertices)
        if reg is not None:
            try:
                kept = load_cleaned_cloud(d)
                cloud = kept if kept is not None else _cleaned_cloud(
                    session.mesh, model, manifest, reg)
                log.static("world/cleaned_cloud", rr.Points3D(
                    cloud, colors=(80, 200, 255), radii=0.002))
            except Exception as err:  # the registration stage may not be built yet
                warnings.append(f"cleaned cloud not shown ({type(err).__name__}: {err})")
        timings["scene"] = time.perf_counter() - step
        step = time.perf_counter()
        _registration(log, model, manifest, reg,
                      None if truth is None else truth.robot_base2world, cloud, cfg)
        timings["registration"] = time.perf_counter() - step
        step = time.perf_counter()
        base = reg.robot_base2world if reg is not None else manifest.seed_base2world
        if traj is not None:
            # the pose guide ran with (a --base-pose, or the registration then), so the
            # drawn robot agrees with the exports of the same trajectory
            base = traj.robot_base2world
            _robot(log, model, traj, base, t0, cfg)
            _zones(log, model, traj, t0)
            _plots(log, model, traj, t0)
            _events(log, traj, t0)
        else:
            _static_robot(log, model, np.asarray(manifest.joints_at_seed), base)
        if record is not None and robot_t is not None:
            _drive(log, model, record, _since(robot_t, t0), base, cfg)
        timings["robot"] = time.perf_counter() - step
        step = time.perf_counter()
        if cfg.hands and len(session.hands):
            point = str(traj.config.get("control_point", "palm")) if traj else "palm"
            _hands(log, session.hands, point, t0)
        timings["hands"] = time.perf_counter() - step
        return log.rows

    bp = blueprint(drive=record is not None)
    size = 0
    if save is not None:
        target = Path(save)
        with atomic_path(target) as tmp:
            try:
                sinks: list[Any] = [rr.FileSink(str(tmp))]
                if connect:
                    sinks.append(rr.GrpcSink(connect))
                rec.set_sinks(*sinks, default_blueprint=bp)
                if spawn:
                    rec.spawn(connect=False, default_blueprint=bp)
            except RuntimeError as err:
                raise _sink_error(err, connect) from None
            try:
                rows = log_all()
                rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
                rec.disconnect()
            except RuntimeError as err:
                # rerun's file writer stops when the disk fills, and says why only in its
                # log: a file read back whole clears the disk, and blames the viewer
                with contextlib.suppress(RuntimeError):
                    rec.disconnect()
                _check_rrd(tmp, target)
                raise _sink_error(err, connect) from None
            size = tmp.stat().st_size
            _check_rrd(tmp, target)
    else:
        try:
            if connect:
                rec.set_sinks(rr.GrpcSink(connect), default_blueprint=bp)
            if spawn:
                rec.spawn(default_blueprint=bp)
            rows = log_all()
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as err:
            raise _sink_error(err, connect) from None
    timings["total"] = time.perf_counter() - t_start
    return ReplayResult(Path(save) if save is not None else None, connect, spawn, rows,
                        tuple(warnings), timings, size)


def _static_robot(log: _Logger, robot: RobotModel, q: F64, base2world: F64) -> None:
    from hgcli.frames import matrix_to_quat_xyzw
    from hgcli.robot.meshes import link_meshes

    rr = log.rr
    poses = robot.link_poses(q)
    for name, mesh in link_meshes(robot, "visual").items():
        p = base2world @ poses[name]
        log.static(f"world/robot/{name}",
                   rr.Mesh3D(vertex_positions=np.asarray(mesh.vertices, np.float32),
                             triangle_indices=np.asarray(mesh.faces, np.uint32),
                             albedo_factor=LINK_COLOR),
                   rr.Transform3D(translation=p[:3, 3],
                                  quaternion=matrix_to_quat_xyzw(p[:3, :3])))


def _sink_error(err: RuntimeError, connect: str | None) -> ReplayError:
    """rerun's RuntimeError for a sink it cannot open or feed (the viewer's, here)."""
    where = f"the viewer at {connect}" if connect else "the viewer"
    return ReplayError(f"rerun: cannot send the recording to {where}: {err}",
                       hint="check the --connect address (e.g. rerun+http://127.0.0.1:9876/"
                            "proxy) and that the viewer runs, or leave out --connect/--spawn")


def _check_rrd(path: Path, target: Path) -> None:
    """Refuse an .rrd rerun could not finish: its file sink reports write errors (a full
    disk) only in its log, so the file is read back (the footer makes this cheap)."""
    import warnings

    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = RrdReader(path).recordings()
    except (RuntimeError, OSError):
        raise ReplayError(f"cannot write {target}: rerun stopped writing it before the end",
                          hint=FULL_DISK_HINT) from None
    if not found:
        raise ReplayError(f"cannot write {target}: the file holds no recording",
                          hint=FULL_DISK_HINT)
