"""The true motion of a scripted session: the robot's joints, the grasps, the person.

``plan_motion`` turns a script into a :class:`Plan`: for every gesture the grasped point on
its link (chosen where a palm can push the link the scripted way, at a height a standing
person reaches, with room to stand), the joint motion it causes (a minimum-jerk change of
one joint for a push; inverse kinematics along the path for a drag, verified within the
joint limits), the hand pose at the grasp and where the person stands. Everything here is
a function of time that can be evaluated for any chunk of frames, so a one-hour session
never needs its whole timeline in memory.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from hgcli.arrays import F64
from hgcli.errors import SimulationError
from hgcli.frames import invert
from hgcli.robot import RobotModel
from hgcli.sim.cell import Cell
from hgcli.sim.config import SimulateConfig
from hgcli.sim.scenarios import Gesture, Script

STAND_OFF_M = 0.55       # person's distance from the grasped surface (horizontal)
REST_HEIGHT_M = 1.05     # height of a resting hand
REACH_Z = (0.3, 1.9)     # heights a standing person reaches comfortably
UP = np.array([0.0, 0.0, 1.0])
APPROACH_M = 0.12        # the last part of a reach runs straight in along the normal


def minjerk(s: F64) -> F64:
    """Minimum-jerk profile 10s³ − 15s⁴ + 6s⁵ of s clipped to [0, 1]."""
    c = np.clip(s, 0.0, 1.0)
    out: F64 = c * c * c * (10.0 - 15.0 * c + 6.0 * c * c)
    return out


@dataclass(frozen=True)
class PlannedGesture:
    """A gesture with its grasp and motion resolved.

    ``grasp_link`` (3,) is the grasped surface point and ``normal_link`` (3,) its outward
    normal, in the link's frame; ``control_link`` (3,) the hand's control point (off the
    surface by the grasp offset), also in the link frame. ``contact_hand2world`` (4, 4) is
    the hand frame at contact. ``drag_t`` (K,) s and ``drag_q`` (K, n) the inverse-kinematics
    samples of a drag. ``station`` (3,) is where the person stands (floor).
    """

    gesture: Gesture
    joint_index: int
    delta: float
    grasp_link: F64
    normal_link: F64
    control_link: F64
    contact_hand2world: F64
    contact_link2world: F64
    station: F64
    dark: bool
    drag_t: F64 | None = None
    drag_q: F64 | None = None


@dataclass
class Plan:
    """The true timeline of a session (times in s from the first frame)."""

    robot: RobotModel
    base2world: F64
    q0: F64
    script: Script
    gestures: list[PlannedGesture]
    control_hand: F64            # (2, 3) control point per hand, hand frame (in contact)
    stations: list[tuple[float, float, F64, F64]]  # (start, end, position, focus)

    # ---- joints -----------------------------------------------------------------------
    def _push_table(self) -> tuple[F64, F64, F64, F64]:
        """Move starts (G,), durations (G,), per-joint deltas (G, n) and the share of the
        move each push stops at (G,: where the hand lets go) of the pushes."""
        key = len(self.gestures)
        if getattr(self, "_push_key", -1) != key:
            pushes = [pg for pg in self.gestures if pg.gesture.kind == "push"
                      and pg.joint_index >= 0]
            deltas = np.zeros((len(pushes), len(self.q0)))
            for i, pg in enumerate(pushes):
                deltas[i, pg.joint_index] = pg.delta
            self._push_cache = (np.array([pg.gesture.move0_s for pg in pushes]),
                                np.array([max(pg.gesture.move_s, 1e-9) for pg in pushes]),
                                deltas, np.array([pg.gesture.let_go for pg in pushes]))
            self._push_key = key
        return self._push_cache

    def joints_at(self, t: F64) -> F64:
        """True joint values (N, n) at times t (N,) s."""
        t = np.asarray(t, float)
        q = np.broadcast_to(self.q0, (len(t), len(self.q0))).copy()
        m0, dur, deltas, let_go = self._push_table()
        if len(m0):
            # a hand that lets go mid-move leaves the link where it was then
            s = np.minimum((t[:, None] - m0[None]) / dur[None], let_go[None])
            q += minjerk(s) @ deltas
        for pg in self.gestures:
            if pg.gesture.kind == "drag":
                _add_motion(q, t, pg)
        return q

    # ---- the person ---------------------------------------------------------------------
    def person_at(self, t: F64) -> tuple[F64, F64]:
        """Where the person stands (N, 3; z: the resting hand's height) and what they look
        at (N, 3), at t (N,).

        Between stations the person walks (minimum jerk, about 0.8 m/s, at least 1 s),
        arriving as the next gesture starts.
        """
        t = np.asarray(t, float)
        starts = np.array([s[0] for s in self.stations])
        ends = np.array([s[1] for s in self.stations])
        pos = np.array([s[2] for s in self.stations])
        foc = np.array([s[3] for s in self.stations])
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
        nxt = np.minimum(k + 1, len(starts) - 1)
        dist = np.linalg.norm(pos[nxt] - pos[k], axis=1)
        walk0 = np.clip(starts[nxt] - np.maximum(1.0, dist / 0.8), ends[k], starts[nxt])
        dur = np.maximum(starts[nxt] - walk0, 1e-6)
        a = np.where((nxt > k) & (t > ends[k]), minjerk((t - walk0) / dur), 0.0)[:, None]
        out_pos: F64 = pos[k] + a * (pos[nxt] - pos[k])
        out_foc: F64 = foc[k] + a * (foc[nxt] - foc[k])
        return out_pos, out_foc


def _add_motion(q: F64, t: F64, pg: PlannedGesture) -> None:
    g = pg.gesture
    if g.kind == "push" and pg.joint_index >= 0:
        s = np.minimum((t - g.move0_s) / max(g.move_s, 1e-9), g.let_go)
        q[:, pg.joint_index] += pg.delta * minjerk(s)
    elif g.kind == "drag" and pg.drag_q is not None and pg.drag_t is not None:
        for j in range(q.shape[1]):
            q[:, j] += np.interp(t, pg.drag_t, pg.drag_q[:, j]) - pg.drag_q[0, j]


# ---- grasp selection --------------------------------------------------------------------
_SAMPLES: dict[tuple[str, str], tuple[F64, F64]] = {}


def _surface_samples(robot: RobotModel, link: str) -> tuple[F64, F64]:
    """(M, 3) points and outward normals on a link's visual surface, in the link frame."""
    key = (str(robot.urdf_path), link)
    if key not in _SAMPLES:
        _SAMPLES[key] = _sample_link(robot, link)
    return _SAMPLES[key]


def _sample_link(robot: RobotModel, link: str) -> tuple[F64, F64]:
    from hgcli.robot.meshes import link_mesh, sample_triangles

    mesh = link_mesh(robot, link, "visual")
    if mesh is None:
        raise SimulationError(f"link {link!r} of robot {robot.name!r} has no geometry to grasp")
    pts, nrm, _face = sample_triangles(np.asarray(mesh.triangles), 1500,
                                       np.random.default_rng(12345), min_area=1e-12)
    return pts, nrm


def _stations_for(p: F64, n: F64, base_xy: F64) -> F64:
    """Standing places (M, 3) facing surface points p (M, 3) with normals n (M, 3):
    ``STAND_OFF_M`` out along the normal's horizontal part (or away from the base)."""
    nh = n.copy()
    nh[:, 2] = 0.0
    away = p.copy()
    away[:, :2] -= base_xy
    away[:, 2] = 0.0
    flat = np.linalg.norm(nh, axis=1) < 0.3
    nh[flat] = away[flat]
    nh /= np.maximum(np.linalg.norm(nh, axis=1, keepdims=True), 1e-9)
    out: F64 = p * np.array([1.0, 1.0, 0.0]) + STAND_OFF_M * nh
    return out


_HULLS: dict[tuple[str, str], F64] = {}


def _hull_planes(robot: RobotModel, link: str) -> F64 | None:
    """Face planes (K, 4) of a link's convex collision hull in its frame: a·x + b ≤ 0 in."""
    from scipy.spatial import ConvexHull

    from hgcli.robot.meshes import link_mesh

    key = (str(robot.urdf_path), link)
    if key not in _HULLS:
        mesh = link_mesh(robot, link, "collision")
        _HULLS[key] = np.zeros((0, 4)) if mesh is None else ConvexHull(
            np.asarray(mesh.vertices)).equations
    planes = _HULLS[key]
    return planes if len(planes) else None


def hull_distance(robot: RobotModel, q: F64, base2world: F64, link: str, points: F64) -> F64:
    """A lower bound (N,) of the distance from world points (N, 3) to a link's convex hull
    (negative inside): the largest signed distance to its face planes."""
    planes = _hull_planes(robot, link)
    if planes is None:
        return np.full(len(points), np.inf)
    l2w = base2world @ robot.link_pose(q, link)
    local = (points - l2w[:3, 3]) @ l2w[:3, :3]
    out: F64 = (local @ planes[:, :3].T + planes[:, 3]).max(axis=1)
    return out


def _distal_clearance(robot: RobotModel, q: F64, base2world: F64, link: str,
                      points: F64) -> F64:
    """Distance bound (N,) from points to the hulls of every link farther out than ``link``."""
    seg = robot.link_segment[link]
    out = np.full(len(points), np.inf)
    for other in robot.link_names:
        if robot.link_segment[other] > seg:
            out = np.minimum(out, hull_distance(robot, q, base2world, other, points))
    return out


def _choose_grasp(plan_robot: RobotModel, cell: Cell, q: F64, g: Gesture, joint_index: int,
                  sign: float, robot_xy: Any, cfg: SimulateConfig) -> tuple[F64, F64, F64]:
    """Grasp point and normal in the link frame, and the person's station (world).

    With ``approach = "side"`` the surface faces across the motion (so the final approach
    along its normal moves no joint), with ``"push"`` against it (the palm pushes). The
    hand's control point must stay ``cfg.zone_clearance_m`` outside the convex hulls
    of the links farther out, whose zones would otherwise win (most distal link wins), and
    preferably so must the point 12 cm out along the normal where the final approach
    starts.
    """
    pts_l, nrm_l = _surface_samples(plan_robot, g.link)
    b2w = cell.robot_base2world
    l2w = b2w @ plan_robot.link_pose(q, g.link)
    p = pts_l @ l2w[:3, :3].T + l2w[:3, 3]
    n = nrm_l @ l2w[:3, :3].T
    if g.kind == "push" and joint_index >= 0:
        origins, dirs = plan_robot.joint_axes_world(q)
        o = b2w[:3, :3] @ origins[joint_index] + b2w[:3, 3]
        a = b2w[:3, :3] @ dirs[joint_index]
        if plan_robot.is_prismatic[joint_index]:
            v = np.broadcast_to(sign * a, p.shape)
        else:
            v = sign * np.cross(a, p - o)
        speed = np.linalg.norm(v, axis=1)
        along = np.einsum("ij,ij->i", n, v) / np.maximum(speed, 1e-9)
        if cfg.approach == "push":
            score = speed * np.clip(-along, 0.0, 1.0) ** 2
        else:
            score = speed * (1.0 - along ** 2) ** 2
    else:
        score = np.sqrt(np.maximum(0.0, 1.0 - n[:, 2] ** 2)) + 1e-3
    ok = (p[:, 2] >= REACH_Z[0]) & (p[:, 2] <= REACH_Z[1]) & (n[:, 2] > -0.3)
    stations = _stations_for(p, n, b2w[:2, 3])
    probe = stations + np.array([0.0, 0.0, 1.0])
    d_env, _ = cell.analytic_sdf(probe)
    d_rob, _ = robot_xy.query(stations[:, :2])
    clear = (d_env > 0.25) & (d_rob > 0.3)
    b2w_ = cell.robot_base2world
    ctrl = p + cfg.grasp_offset_m * n
    distal = _distal_clearance(plan_robot, q, b2w_, g.link, ctrl) > cfg.zone_clearance_m
    approach = _distal_clearance(plan_robot, q, b2w_, g.link, ctrl + APPROACH_M * n) \
        > cfg.zone_clearance_m
    for mask in (ok & clear & distal & approach, ok & clear & distal, ok & distal,
                 ok & clear, ok, np.ones(len(p), bool)):
        cand = np.flatnonzero(mask & (score > 0))
        if len(cand):
            best = int(cand[np.argmax(score[cand])])
            return pts_l[best], nrm_l[best], stations[best]
    raise SimulationError(f"no place on {g.link} to grasp for gesture at {g.start_s} s")


def _contact_pose(p: F64, n: F64, motion: F64, control_hand: F64, offset: float) -> F64:
    """Hand frame at a grasp: palm towards the surface (hand z = outward normal), fingers
    along the surface, pointing up where they can; control point ``offset`` off it."""
    z = n / np.linalg.norm(n)
    x = UP - (UP @ z) * z
    if np.linalg.norm(x) < 0.3:
        x = motion - (motion @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x, y, z])
    out[:3, 3] = p + offset * z - out[:3, :3] @ control_hand
    return out


def _drag_ik(robot: RobotModel, q_start: F64, link: str, point_link: F64,
             path_base: F64, g: Gesture, rate_hz: float) -> tuple[F64, F64]:
    """Joint samples that carry ``point_link`` along ``path_base`` (K, 3) offsets (base
    frame) with the link's orientation kept. Raises when it leaves reach or limits."""
    seg = np.linalg.norm(np.diff(path_base, axis=0), axis=1)
    length = float(seg.sum())
    k = max(2, int(np.ceil(g.move_s * rate_hz)) + 1)
    ts = np.linspace(0.0, g.move_s, k)
    s = minjerk(ts / max(g.move_s, 1e-9)) * length
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    offsets = np.stack([np.interp(s, cum, path_base[:, i]) for i in range(3)], axis=1)
    pose0 = robot.link_pose(q_start, link)
    p0 = pose0[:3, :3] @ point_link + pose0[:3, 3]
    r0 = pose0[:3, :3]
    q = q_start.copy()
    out = np.empty((k, robot.dof))
    # Position first: orientation errors weigh less, so a wrist near its singularity
    # (A5 = 0 at the KR 5's home) does not stall the solve.
    weight = np.array([1.0, 1.0, 1.0, 0.3, 0.3, 0.3])
    for i in range(k):
        target = p0 + offsets[i]
        err = np.zeros(6)
        for _ in range(50):
            pose = robot.link_pose(q, link)
            p = pose[:3, :3] @ point_link + pose[:3, 3]
            rerr = r0 @ pose[:3, :3].T
            ang = np.array([rerr[2, 1] - rerr[1, 2], rerr[0, 2] - rerr[2, 0],
                            rerr[1, 0] - rerr[0, 1]]) / 2.0
            err = np.concatenate([target - p, ang]) * weight
            if np.linalg.norm(err[:3]) < 1e-5 and np.linalg.norm(err[3:]) < 1e-4:
                break
            jac = robot.jacobian(q, point_link, link) * weight[:, None]
            q = q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        if np.linalg.norm(err[:3]) > 1e-3 or not robot.within_limits(q):
            raise SimulationError(f"the drag at {g.start_s:.2f} s leaves the robot's reach "
                                  "or joint limits", hint="shorten its path_m")
        out[i] = q
    return g.move0_s + ts, out


def plan_motion(cfg: SimulateConfig, robot: RobotModel, cell: Cell, script: Script,
                q0: F64, control_hand: F64) -> Plan:
    """Resolve every gesture of ``script`` (see module docstring)."""
    b2w = cell.robot_base2world
    plan = Plan(robot, b2w, q0, script, [], control_hand, [])
    from scipy.spatial import cKDTree

    robot_xy = cKDTree(np.concatenate([np.asarray(m.vertices)[:, :2]
                                       for m in cell.robot_meshes.values()]))
    for g in sorted(script.gestures, key=lambda g: g.start_s):
        for other in plan.gestures:
            og = other.gesture
            moving = g.kind != "hold" and og.kind != "hold"
            if moving and og.move0_s < g.move1_s and g.move0_s < og.move1_s and (
                    g.kind == "drag" or og.kind == "drag"):
                raise SimulationError(f"the drag at {min(g.start_s, og.start_s)} s overlaps "
                                      "another motion", hint="move the gestures apart")
        q_c = plan.joints_at(np.array([g.contact_s]))[0]
        j = robot.joint_names.index(g.joint) if g.kind == "push" else -1
        delta = float(np.radians(g.delta_deg)) if j >= 0 and not robot.is_prismatic[j] \
            else g.delta_deg
        if j >= 0:
            q_end = plan.joints_at(np.array([g.move1_s]))[0]
            if not robot.within_limits(q_end + delta * np.eye(robot.dof)[j]):
                if not script.extra.get("lenient"):
                    raise SimulationError(f"the push at {g.start_s} s drives {g.joint} past "
                                          "its limits",
                                          hint="change delta_deg or the seed joints")
                # Random scripts (stress) push only as far as the limit (less 2°) allows.
                room = np.radians(2.0)
                target = np.clip(q_end[j] + delta, robot.lower[j] + room,
                                 robot.upper[j] - room)
                delta = float(target - q_end[j])
        pt, nr, station = _choose_grasp(robot, cell, q_c, g, j, 1.0 if delta >= 0 else -1.0,
                                        robot_xy, cfg)
        l2w = b2w @ robot.link_pose(q_c, g.link)
        p = l2w[:3, :3] @ pt + l2w[:3, 3]
        n = l2w[:3, :3] @ nr
        contact = _contact_pose(p, n, UP, control_hand[g.hand], cfg.grasp_offset_m)
        ctrl_world = contact[:3, :3] @ control_hand[g.hand] + contact[:3, 3]
        ctrl_link = invert(l2w)[:3, :3] @ ctrl_world + invert(l2w)[:3, 3]
        drag_t = drag_q = None
        if g.kind == "drag":
            path = np.asarray(g.path_m, float)
            path_base = (path - path[0]) @ b2w[:3, :3]
            q_m = plan.joints_at(np.array([g.move0_s]))[0]
            try:
                drag_t, drag_q = _drag_ik(robot, q_m, g.link, ctrl_link, path_base, g,
                                          20.0)
            except SimulationError:
                if not script.extra.get("lenient"):
                    raise
                # Random scripts (stress) hold the flange instead of an impossible drag.
                g = dataclasses.replace(g, kind="hold", path_m=())  # noqa: PLW2901
        plan.gestures.append(PlannedGesture(
            gesture=g, joint_index=j, delta=delta, grasp_link=pt, normal_link=nr,
            control_link=ctrl_link, contact_hand2world=contact, contact_link2world=l2w,
            station=station, dark=g.link in cell.dark_links or (
                g.kind == "drag" and cfg.tool), drag_t=drag_t, drag_q=drag_q))
    plan.stations = _stations(plan, cell)
    return plan


def _stations(plan: Plan, cell: Cell) -> list[tuple[float, float, F64, F64]]:
    """Where the person stands while gestures overlap in time, and what they look at."""
    b2w = cell.robot_base2world
    centre = b2w[:3, 3] + np.array([0.0, 0.0, 0.8])
    groups: list[list[PlannedGesture]] = []
    for pg in sorted(plan.gestures, key=lambda x: x.gesture.start_s):
        if groups and pg.gesture.start_s < max(x.gesture.end_s for x in groups[-1]):
            groups[-1].append(pg)
        else:
            groups.append([pg])
    out = []
    for grp in groups:
        pos = np.mean([x.station for x in grp], axis=0)
        focus = np.mean([x.contact_hand2world[:3, 3] for x in grp], axis=0)
        # A person bends for a low grasp: the resting hand (the station's z) sits 30 cm
        # above the grasp, between 0.55 m and the standing rest height.
        pos[2] = float(np.clip(focus[2] + 0.3, 0.55, REST_HEIGHT_M))
        out.append((min(x.gesture.start_s for x in grp), max(x.gesture.end_s for x in grp),
                    pos, focus))
    if not out:
        front = b2w[:3, :3] @ np.array([1.4, -0.3, 0.0]) + b2w[:3, 3]
        front[2] = REST_HEIGHT_M
        out.append((0.0, plan.script.duration_s, front, centre))
    return out


def info(plan: Plan) -> dict[str, Any]:
    """Plain description of the plan for the ground truth's parameters."""
    return {
        "gestures": [{
            "kind": pg.gesture.kind, "hand": pg.gesture.hand, "link": pg.gesture.link,
            "joint": pg.gesture.joint, "delta": pg.delta,
            "start_s": pg.gesture.start_s, "contact_s": pg.gesture.contact_s,
            "move0_s": pg.gesture.move0_s, "move1_s": pg.gesture.move1_s,
            "release_s": pg.gesture.release_s, "end_s": pg.gesture.end_s,
            "grasp_point_in_link": pg.grasp_link, "grasp_normal_in_link": pg.normal_link,
            "control_point_in_link": pg.control_link, "dark_surface": pg.dark,
        } for pg in plan.gestures],
    }
