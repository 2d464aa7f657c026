"""The per-frame guidance solver: hands in, raw joint targets out, state held between frames.

:class:`GuidanceSolver` runs gating, filtering, zones, engagement and the decomposition
for one hand frame (:meth:`GuidanceSolver.step`, for live streams) or for a whole block of
frames in one compiled loop (:meth:`GuidanceSolver.run`, for offline sessions): both go
through the same numba kernel, so they give the same targets bit for bit.

Hooks (their protocols in :mod:`hgcli.guidance.types`): ``gain`` (a ``GainProvider``,
per-frame gain), ``ee`` (an ``EeHook``: when ``mode`` is ``ee``, or ``auto`` and a hand
moves the tool's zone, the kernel hands that frame's motion to it instead of the
decomposition).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import F32, I64, U8
from hgcli.frames import invert
from hgcli.guidance._jit import jit
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.decomposition import decompose
from hgcli.guidance.engagement import (
    CP_INDEX,
    CP_PALM,
    CP_PINCH,
    ENGAGE_PINCH,
    ENGAGE_TOUCH,
    GATE_GLITCH,
    GATE_INVALID,
    GATE_RESTART,
    HF_GRASP,
    HF_LOST,
    HF_POINT,
    HF_PREV,
    HF_SIZE,
    HF_SPEED,
    HI_LINK,
    HI_LOST_LINK,
    HI_LOST_T,
    HI_PINCH,
    HI_SEQ,
    HI_SIZE,
    gate_hand,
    motion_order,
)
from hgcli.guidance.kinematics import chain_frames
from hgcli.guidance.types import (
    ST_FAULT,
    ST_IDLE,
    ST_OK,
    ST_RELEASED,
    EeHook,
    EeRequest,
    FrameBatch,
    FrameResult,
    GainProvider,
)
from hgcli.guidance.zones import ZoneSet, build_zones, inside_zone, zone_containing
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import Event

# Event kinds the kernel emits (codes in its event buffer).
EV_ENGAGE, EV_RELEASE, EV_LIMIT, EV_LOST, EV_GLITCH, EV_RESUME = 0, 1, 2, 3, 4, 5
EVENT_NAMES = ("engage", "release", "limit_reached", "tracking_lost", "glitch", "resume")
# Modes.
MODE_JOINT, MODE_EE, MODE_AUTO = 0, 1, 2

# Kernel parameter slots.
(P_CP, P_ENGAGE, P_PON, P_POFF, P_MARGIN, P_RELEASE, P_TWO, P_DB, P_MINC, P_BETA, P_DC,
 P_PASSES, P_GLITCH, P_MODE, P_EEZONE, P_ENGAGE_SPEED, P_RELEASE_SPEED, P_RESUME) = range(18)
N_PARAMS = 18
# A returning hand resumes its link if it is within this of where it was lost, plus the
# release speed times the gap (a hand moving faster would have let go).
RESUME_SLACK_M = 0.02
# Global state slots: engage counter, clamped-joint mask, pending ee hand + 1.
G_SEQ, G_CLAMP, G_EE = 0, 1, 2


@jit
def _emit(ev: I64, count: I64, frame: int, kind: int, hand: int, arg: int) -> None:
    k = count[0]
    if k < ev.shape[0]:
        ev[k, 0], ev[k, 1], ev[k, 2], ev[k, 3] = frame, kind, hand, arg
        count[0] = k + 1


@jit
def _finish_frame(i: int, q: F64, hf: F64, hi: I64, status: int, target: F64,
                  link: NDArray[np.int16], st: NDArray[np.int8], grasp: F64) -> None:
    """Write frame ``i``'s outputs and make the current points the previous ones."""
    for k in range(q.shape[0]):
        target[i, k] = q[k]
    for h in range(2):
        link[i, h] = hi[h, HI_LINK]
        for c in range(3):
            if hi[h, HI_LINK] >= 0:
                grasp[i, h, c] = hf[h, HF_GRASP + c]
                hf[h, HF_PREV + c] = hf[h, HF_POINT + c]
            else:
                grasp[i, h, c] = np.nan
    st[i] = status


@jit
def run_frames(t_ns: I64, pos: F32, flags: U8, gains: F64, world2base: F64, q: F64, hf: F64,
               hi: I64, gs: I64, par: F64, origins: F64, axes: F64,
               prismatic: NDArray[np.bool_], lower: F64, upper: F64, zsegment: I64,
               normals: F64, offsets: F64, zstart: I64, target: F64,
               link: NDArray[np.int16], st: NDArray[np.int8], grasp: F64, ev: I64,
               ev_count: I64, start: int, stop: int) -> int:
    """Process frames ``start .. stop - 1``; returns the frame after the last one finished.

    Inputs per frame: ``t_ns`` (F,), ``pos`` (F, 2, 26, 3) world, ``flags`` (F, 2, 26),
    ``gains`` (F,). State (in place): ``q`` (n,), ``hf`` (2, HF_SIZE), ``hi`` (2, HI_SIZE),
    ``gs`` (3,). Outputs per frame into ``target``, ``link``, ``st``, ``grasp``; events
    into ``ev`` (E, 4: frame, kind, hand, link or joint). When a frame's motion belongs to
    the end-effector hook it stops before that motion, sets ``gs[G_EE]`` to hand + 1 and
    returns that frame's index.
    """
    n = q.shape[0]
    seg = np.empty((n + 1, 4, 4))
    seg2 = np.empty((n + 1, 4, 4))
    joint = np.empty((n, 4, 4))
    motion = np.empty((4, 4))
    raw = np.empty(3)
    p0 = np.empty(3)
    p1 = np.empty(3)
    cp = int(par[P_CP])
    engage_pinch = int(par[P_ENGAGE]) == ENGAGE_PINCH
    margin, release = par[P_MARGIN], par[P_MARGIN] + par[P_RELEASE]
    passes = int(par[P_PASSES])
    mode, ee_zone = int(par[P_MODE]), int(par[P_EEZONE])
    average = int(par[P_TWO]) == 1
    engage_speed, release_speed = par[P_ENGAGE_SPEED], par[P_RELEASE_SPEED]
    resume_ns = par[P_RESUME]
    gs[G_EE] = 0
    for i in range(start, stop):
        chain_frames(q, origins, axes, prismatic, seg, joint, motion)
        fault = False
        released = False
        valid = np.zeros(2, np.bool_)
        fresh = np.zeros(2, np.bool_)
        for h in range(2):
            was = hi[h, HI_LINK]
            g = gate_hand(t_ns[i], pos[i, h], flags[i, h], hf[h], hi[h], world2base, cp,
                          par[P_GLITCH], par[P_MINC], par[P_BETA], par[P_DC], par[P_DB],
                          par[P_PON], par[P_POFF], raw)
            if g == GATE_INVALID:
                if was >= 0:
                    _emit(ev, ev_count, i, EV_LOST, h, was)
                    hi[h, HI_LINK] = -1
                    fault = True
                    # remember what it held, and where, for a resume when it comes back
                    hi[h, HI_LOST_LINK] = was
                    hi[h, HI_LOST_T] = t_ns[i]
                    for c in range(3):
                        hf[h, HF_LOST + c] = hf[h, HF_POINT + c]
                continue
            if g == GATE_GLITCH or (g == GATE_RESTART and was >= 0):
                # a restart while engaged only comes from a repeated or backward timestamp
                _emit(ev, ev_count, i, EV_GLITCH, h, was)
                if was >= 0:
                    hi[h, HI_LINK] = -1
                    fault = True
            valid[h] = True
            lost = hi[h, HI_LOST_LINK]
            hi[h, HI_LOST_LINK] = -1   # one chance: the first valid frame after the loss
            point = hf[h, HF_POINT:HF_POINT + 3]
            cur = hi[h, HI_LINK]
            speed = hf[h, HF_SPEED]
            if cur >= 0:
                hold = (hi[h, HI_PINCH] == 1) if engage_pinch else inside_zone(
                    point, cur, seg, zsegment, normals, offsets, zstart, release)
                if not hold or speed > release_speed:
                    _emit(ev, ev_count, i, EV_RELEASE, h, cur)
                    hi[h, HI_LINK] = -1
                    released = True
            z = -1
            resumed = False
            if hi[h, HI_LINK] < 0 and (not engage_pinch or hi[h, HI_PINCH] == 1):
                if lost >= 0 and g == GATE_RESTART:
                    # Back after a tracking loss: the link it held is taken again whatever
                    # the hand's speed, if it returns soon, near where it was, inside that
                    # zone (a hand that comes back elsewhere does not).
                    gap = t_ns[i] - hi[h, HI_LOST_T]
                    d0 = point[0] - hf[h, HF_LOST]
                    d1 = point[1] - hf[h, HF_LOST + 1]
                    d2 = point[2] - hf[h, HF_LOST + 2]
                    if 0 < gap <= resume_ns and math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= (
                            RESUME_SLACK_M + release_speed * gap * 1e-9) and inside_zone(
                                point, lost, seg, zsegment, normals, offsets, zstart, release):
                        z = lost
                        resumed = True
                if z < 0 and speed < engage_speed:
                    z = zone_containing(point, seg, zsegment, normals, offsets, zstart,
                                        margin)
                if z >= 0:
                    hi[h, HI_LINK] = z
                    hi[h, HI_SEQ] = gs[G_SEQ]
                    gs[G_SEQ] += 1
                    fresh[h] = True
                    f = seg[zsegment[z]]
                    for c in range(3):
                        hf[h, HF_PREV + c] = point[c]
                        hf[h, HF_GRASP + c] = ((point[0] - f[0, 3]) * f[0, c]
                                               + (point[1] - f[1, 3]) * f[1, c]
                                               + (point[2] - f[2, 3]) * f[2, c])
                    _emit(ev, ev_count, i, EV_RESUME if resumed else EV_ENGAGE, h, z)
        moving = np.zeros(2, np.bool_)
        for h in range(2):
            moving[h] = valid[h] and hi[h, HI_LINK] >= 0 and not fresh[h]
        ok = (valid[0] and hi[0, HI_LINK] >= 0) or (valid[1] and hi[1, HI_LINK] >= 0)
        status = ST_OK if ok else (ST_FAULT if fault else (ST_RELEASED if released
                                                           else ST_IDLE))
        if mode != MODE_JOINT:
            for h in range(2):
                if moving[h] and (mode == MODE_EE or hi[h, HI_LINK] == ee_zone):
                    gs[G_EE] = h + 1
                    st[i] = status
                    return i
        a, b = motion_order(hi[0, HI_LINK] if valid[0] else -1,
                            hi[1, HI_LINK] if valid[1] else -1, zsegment,
                            hi[0, HI_SEQ], hi[1, HI_SEQ])
        la, lb = hi[a, HI_LINK], hi[b, HI_LINK]
        same = valid[a] and valid[b] and la >= 0 and la == lb
        clamped = 0
        did_move = False
        g_i = gains[i]
        if moving[a]:
            for c in range(3):
                p0[c] = hf[a, HF_PREV + c]
                p1[c] = p0[c] + g_i * (hf[a, HF_POINT + c] - p0[c])
            if same and average and moving[b]:
                for c in range(3):
                    pb = hf[b, HF_PREV + c]
                    p0[c] = 0.5 * (p0[c] + pb)
                    p1[c] = 0.5 * (p1[c] + pb + g_i * (hf[b, HF_POINT + c] - pb))
            clamped |= decompose(q, p0, p1, 0, zsegment[la], passes, origins, axes,
                                 prismatic, lower, upper, seg2, joint, motion)
            did_move = True
        if moving[b] and not same:
            lo = zsegment[la] if (valid[a] and la >= 0) else 0
            sb = zsegment[lb]
            # Carry b's previous point along with what a's update did to b's link.
            chain_frames(q, origins, axes, prismatic, seg2, joint, motion)
            fo, fn = seg[sb], seg2[sb]
            for c in range(3):
                raw[c] = ((hf[b, HF_PREV] - fo[0, 3]) * fo[0, c]
                          + (hf[b, HF_PREV + 1] - fo[1, 3]) * fo[1, c]
                          + (hf[b, HF_PREV + 2] - fo[2, 3]) * fo[2, c])
            for c in range(3):
                p0[c] = fn[c, 0] * raw[0] + fn[c, 1] * raw[1] + fn[c, 2] * raw[2] + fn[c, 3]
                p1[c] = hf[b, HF_PREV + c] + g_i * (hf[b, HF_POINT + c] - hf[b, HF_PREV + c])
            if lo < sb:
                clamped |= decompose(q, p0, p1, lo, sb, passes, origins, axes, prismatic,
                                     lower, upper, seg2, joint, motion)
            did_move = True
        if did_move:
            new = clamped & ~gs[G_CLAMP]
            for k in range(n):
                if (new >> k) & 1:
                    _emit(ev, ev_count, i, EV_LIMIT, a if moving[a] else b, k)
            gs[G_CLAMP] = clamped
        _finish_frame(i, q, hf, hi, status, target, link, st, grasp)
    return stop


def kernel_params(cfg: GuideConfig, ee_zone: int = -1) -> F64:
    """The kernel's parameter vector (P_* slots) for a config."""
    par = np.zeros(N_PARAMS)
    par[P_CP] = {"palm": CP_PALM, "index_tip": CP_INDEX, "pinch": CP_PINCH}[cfg.control_point]
    par[P_ENGAGE] = ENGAGE_PINCH if cfg.engage == "pinch" else ENGAGE_TOUCH
    par[P_PON], par[P_POFF] = cfg.pinch_on_m, cfg.pinch_off_m
    par[P_MARGIN], par[P_RELEASE] = cfg.zone_margin_m, cfg.release_margin_m
    par[P_TWO] = 1.0 if cfg.two_hands == "average" else 0.0
    par[P_DB] = cfg.dead_band_m
    par[P_MINC], par[P_BETA], par[P_DC] = (cfg.filter_min_cutoff_hz, cfg.filter_beta,
                                           cfg.filter_d_cutoff_hz)
    par[P_PASSES] = cfg.passes
    par[P_GLITCH] = cfg.glitch_speed_m_s
    par[P_MODE] = {"joint": MODE_JOINT, "ee": MODE_EE, "auto": MODE_AUTO}[cfg.mode]
    par[P_EEZONE] = ee_zone
    par[P_ENGAGE_SPEED] = cfg.engage_speed_m_s
    par[P_RELEASE_SPEED] = cfg.release_speed_m_s
    # A hand may resume within the watchdog time only: after a watchdog stop the solver
    # starts over and a hand engages again by settling (the drivers solve ahead of the
    # clock, so what a hand did during the stop is not known to the restart).
    par[P_RESUME] = cfg.watchdog_s * 1e9 if cfg.resume else 0.0
    return par


class GuidanceSolver:
    """Hands → raw joint targets, one frame or a block at a time, holding the state.

    ``robot``; ``base2world`` (4, 4) the robot's registered pose; ``q0`` (n,) the joint
    values at the start (the session's ``joints_at_seed``). ``zones`` defaults to
    :func:`build_zones` with the config's margin. ``gain`` and ``ee`` are the hooks.
    """

    def __init__(self, robot: RobotModel, base2world: ArrayLike, cfg: GuideConfig,
                 q0: ArrayLike, *, zones: ZoneSet | None = None,
                 gain: GainProvider | None = None, ee: EeHook | None = None) -> None:
        self.robot = robot
        self.cfg = cfg
        self.base2world = np.asarray(base2world, dtype=np.float64)
        self.world2base = np.ascontiguousarray(invert(self.base2world))
        self.zones = zones if zones is not None else build_zones(robot, cfg.zone_margin_m)
        tool_zone = -1
        tip_seg = robot.link_segment[robot.tip_link]
        for k, name in enumerate(self.zones.link_names):
            if robot.link_segment[name] == tip_seg:
                tool_zone = k
        self.tool_zone = tool_zone
        self.gain_provider = gain
        self.ee = ee
        self._par = kernel_params(cfg, tool_zone)
        self._origins = np.ascontiguousarray(robot.segment_origins)
        self._axes = np.ascontiguousarray(robot.axes)
        self._prismatic = np.ascontiguousarray(robot.is_prismatic)
        self._lower = np.ascontiguousarray(robot.lower)
        self._upper = np.ascontiguousarray(robot.upper)
        self.q = np.ascontiguousarray(robot.check_joints(q0, what="start joint values"),
                                      dtype=np.float64).copy()
        self._hf = np.zeros((2, HF_SIZE))
        self._hi = np.zeros((2, HI_SIZE), np.int64)
        self._gs = np.zeros(3, np.int64)
        self.reset(self.q)

    def reset(self, q: ArrayLike) -> None:
        """Start over at joint values ``q`` (n,): both hands released, filters cleared.

        The watchdog's controlled stop calls this with the pose the robot stopped at.
        """
        self.q[:] = self.robot.check_joints(q, what="joint values")
        self._hf[:] = 0.0
        self._hi[:] = 0
        self._hi[:, HI_LINK] = -1
        self._hi[:, HI_LOST_LINK] = -1
        self._gs[:] = 0

    def save_state(self) -> tuple[F64, F64, I64, I64]:
        """The state between frames (joint values, hand filters, engagements), for
        :meth:`restore_state` (the hooks keep theirs)."""
        return self.q.copy(), self._hf.copy(), self._hi.copy(), self._gs.copy()

    def restore_state(self, state: tuple[F64, F64, I64, I64]) -> None:
        """Go back to a state :meth:`save_state` returned."""
        self.q[:], self._hf[:], self._hi[:], self._gs[:] = state

    def reanchor(self, q: ArrayLike) -> F64:
        """Pull the target back to joint values ``q`` (n,) (the bounded lead): the engaged
        hands keep their links, each grasp slides to where the hand now is on its link at
        ``q``, and each engagement counts as new for the end-effector hook (which then
        starts its drag from ``q``). Returns the new grasp points (2, 3) (NaN: not
        engaged), in the links' segment frames."""
        self.q[:] = np.clip(self.robot.check_joints(q, what="re-anchored joint values"),
                            self._lower, self._upper)
        seg = self.robot.segment_frames(self.q)
        out = np.full((2, 3), np.nan)
        engaged = [h for h in range(2) if self._hi[h, HI_LINK] >= 0]
        for h in sorted(engaged, key=lambda h: int(self._hi[h, HI_SEQ])):
            f = seg[self.zones.segment[int(self._hi[h, HI_LINK])]]
            local = f[:3, :3].T @ (self._hf[h, HF_POINT:HF_POINT + 3] - f[:3, 3])
            self._hf[h, HF_GRASP:HF_GRASP + 3] = local
            out[h] = local
            self._hi[h, HI_SEQ] = self._gs[G_SEQ]
            self._gs[G_SEQ] += 1
        return out

    def gains(self, t_ns: I64, position: F32, flags: U8) -> F64:
        """The gain of each frame (the provider's, else the config's)."""
        if self.gain_provider is None:
            return np.full(len(t_ns), self.cfg.gain)
        out = np.asarray(self.gain_provider(t_ns, position, flags), dtype=np.float64)
        if out.shape != (len(t_ns),) or not np.all(np.isfinite(out)):
            from hgcli.errors import GuidanceError

            raise GuidanceError("the gain provider returned gains of the wrong shape or "
                                "non-finite values")
        return np.clip(out, 0.0, 10.0)

    def run(self, t_ns: ArrayLike, position: ArrayLike, flags: ArrayLike,
            orientation: ArrayLike | None = None) -> FrameBatch:
        """Process a block of frames: ``t_ns`` (F,), ``position`` (F, 2, 26, 3) world,
        ``flags`` (F, 2, 26), optional ``orientation`` (F, 2, 26, 4) for the ee hook."""
        t = np.ascontiguousarray(t_ns, dtype=np.int64)
        pos = np.ascontiguousarray(position, dtype=np.float32)
        flg = np.ascontiguousarray(flags, dtype=np.uint8)
        count = len(t)
        n = self.robot.dof
        gains = self.gains(t, pos, flg)
        target = np.empty((count, n))
        link = np.full((count, 2), -1, np.int16)
        st = np.zeros(count, np.int8)
        grasp = np.full((count, 2, 3), np.nan)
        ev = np.zeros((8 * count + 16, 4), np.int64)
        ev_count = np.zeros(1, np.int64)
        extra: list[tuple[int, Event]] = []
        i = 0
        z = self.zones
        while i < count:
            i = run_frames(t, pos, flg, gains, self.world2base, self.q, self._hf, self._hi,
                           self._gs, self._par, self._origins, self._axes, self._prismatic,
                           self._lower, self._upper, z.segment, z.normals, z.offsets,
                           z.start, target, link, st, grasp, ev, ev_count, i, count)
            if i < count:  # the end-effector hook takes this frame's motion
                extra.extend(self._ee_frame(i, t, pos, flg, orientation, gains, target,
                                            link, st, grasp))
                i += 1
        events = [self._event(int(t[r[0]]), int(r[1]), int(r[2]), int(r[3]))
                  for r in ev[: ev_count[0]]]
        if extra:
            events = sorted(events + [e for _, e in extra], key=lambda e: e.t_ns)
        return FrameBatch(t, target, link, st, grasp, gains, events)

    def step(self, t_ns: int, position: ArrayLike, flags: ArrayLike,
             orientation: ArrayLike | None = None) -> FrameResult:
        """Process one frame: ``position`` (2, 26, 3) world, ``flags`` (2, 26)."""
        pos = np.asarray(position, dtype=np.float32)[None]
        flg = np.asarray(flags, dtype=np.uint8)[None]
        ori = None if orientation is None else np.asarray(orientation, np.float32)[None]
        batch = self.run(np.array([t_ns], np.int64), pos, flg, ori)
        return FrameResult(int(t_ns), batch.target[0], batch.link[0], int(batch.status[0]),
                           batch.grasp_local[0], tuple(batch.events))

    def _event(self, t_ns: int, kind: int, hand: int, arg: int) -> Event:
        if kind == EV_LIMIT:
            return Event(t_ns, EVENT_NAMES[kind], hand, "", self.robot.joint_names[arg])
        name = self.zones.link_names[arg] if arg >= 0 else ""
        return Event(t_ns, EVENT_NAMES[kind], hand, name)

    def _ee_frame(self, i: int, t: I64, pos: F32, flg: U8, orientation: ArrayLike | None,
                  gains: F64, target: F64, link: NDArray[np.int16], st: NDArray[np.int8],
                  grasp: F64) -> list[tuple[int, Event]]:
        if self.ee is None:
            from hgcli.errors import GuidanceError

            raise GuidanceError(f"[guide] mode {self.cfg.mode!r} needs the end-effector drag "
                                "hook, and this solver has none",
                                hint="use guide_session, or set GuidanceSolver.ee")
        h = int(self._gs[G_EE]) - 1
        ori = None if orientation is None else np.asarray(orientation, np.float32)[i, h]
        req = EeRequest(
            t_ns=int(t[i]), hand=h, link=int(self._hi[h, HI_LINK]),
            engage_seq=int(self._hi[h, HI_SEQ]), q=self.q.copy(),
            previous=self._hf[h, HF_PREV:HF_PREV + 3].copy(),
            current=self._hf[h, HF_POINT:HF_POINT + 3].copy(),
            grasp_local=self._hf[h, HF_GRASP:HF_GRASP + 3].copy(), gain=float(gains[i]),
            position=pos[i, h], orientation=ori)
        q_new, events = self.ee(req)
        q_new = np.clip(self.robot.check_joints(q_new, what="end-effector drag result"),
                        self._lower, self._upper)
        self.q[:] = q_new
        _finish_frame(i, self.q, self._hf, self._hi, int(st[i]), target, link, st, grasp)
        return [(i, e) for e in events]
