"""OpenXR 26-joint hands and a head, as a headset tracks them, chunk by chunk.

The true hand frame comes from the plan (rest at the person's side, reach, ride on the
grasped link, leave); the skeleton is a fixed right hand (mirrored for the left) that can
blend into a pinch (thumb and index tips together). What the headset records differs from
the truth by:

- latency: frame t shows the hand at t − ``latency_ms``;
- a slow tracking error per hand (a sum of sinusoids with correlation time about
  ``hand_noise_tau_s``, ``hand_noise_m`` per axis) and per-joint jitter (``hand_jitter_m``);
- dropouts: intervals with the hand untracked (positions NaN, flags 0), short and long,
  drawn at the configured rates, more often while the hand touches the robot
  (``near_robot_factor``) and more still on dark links (``dark_surface_factor``), plus the
  script's own;
- glitches: single frames where the whole hand jumps;
- single joints flagged invalid now and then.

Hand frame: origin at the palm joint, x towards the fingers, z out of the back of the hand,
y = z × x. OpenXR joint frames: −z along the bone towards the finger tip, +y dorsal.
Head frame: x forward, y left, z up (REP-103 body).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.frames import quat_from_matrix
from hgcli.session.model import ALL_VALID, LEFT, N_HAND_JOINTS, PALM, RIGHT
from hgcli.sim.config import SimulateConfig
from hgcli.sim.motion import APPROACH_M, REST_HEIGHT_M, Plan, minjerk

# Right hand, open, in the hand frame (m): palm, wrist, thumb ×4, index … little ×5.
_OPEN = np.array([
    [0.000, 0.000, 0.000], [-0.070, 0.000, 0.000],
    [-0.050, 0.022, -0.010], [-0.015, 0.045, -0.015], [0.015, 0.062, -0.018],
    [0.038, 0.076, -0.020],
    [-0.060, 0.012, 0.000], [0.035, 0.024, 0.000], [0.075, 0.026, -0.006],
    [0.099, 0.027, -0.012], [0.118, 0.027, -0.018],
    [-0.060, 0.002, 0.000], [0.038, 0.004, 0.000], [0.083, 0.004, -0.007],
    [0.110, 0.004, -0.013], [0.131, 0.004, -0.019],
    [-0.060, -0.010, 0.000], [0.033, -0.015, 0.000], [0.074, -0.016, -0.007],
    [0.099, -0.017, -0.013], [0.118, -0.017, -0.019],
    [-0.058, -0.020, 0.000], [0.027, -0.032, -0.002], [0.059, -0.036, -0.008],
    [0.079, -0.038, -0.013], [0.096, -0.039, -0.018],
])
# Pinch: index curls and the thumb swings so both tips meet at (0.072, 0.048, -0.045).
_PINCH = _OPEN.copy()
_PINCH[3:6] = [[-0.010, 0.046, -0.028], [0.030, 0.054, -0.040], [0.072, 0.048, -0.045]]
_PINCH[8:11] = [[0.068, 0.030, -0.026], [0.078, 0.040, -0.040], [0.072, 0.048, -0.045]]
_PINCH[13:16] = [[0.075, 0.006, -0.030], [0.085, 0.008, -0.050], [0.080, 0.010, -0.065]]
_PINCH[18:21] = [[0.066, -0.014, -0.030], [0.074, -0.012, -0.049], [0.070, -0.010, -0.062]]
_PINCH[23:26] = [[0.053, -0.032, -0.028], [0.059, -0.030, -0.043], [0.056, -0.028, -0.054]]
RADIUS = np.array([0.024, 0.020] + [0.014, 0.012, 0.010, 0.008] + [0.013, 0.011, 0.009,
                  0.008, 0.007] * 2 + [0.012, 0.010, 0.008, 0.007, 0.006] * 2, np.float32)
# The joint each joint's bone points to (tips point like their distal bone).
_NEXT = np.array([-1, 0, 3, 4, 5, -2, 7, 8, 9, 10, -2, 12, 13, 14, 15, -2,
                  17, 18, 19, 20, -2, 22, 23, 24, 25, -2])


def skeleton(pinch: F64, hand: int) -> F64:
    """Joint positions (N, 26, 3) in the hand frame for pinch amounts (N,) in [0, 1]."""
    a = np.clip(pinch, 0.0, 1.0)[:, None, None]
    pts: F64 = _OPEN[None] + a * (_PINCH - _OPEN)[None]
    if hand == LEFT:
        pts = pts * np.array([1.0, -1.0, 1.0])
    return pts


def control_point(kind: str, pinch: bool, hand: int) -> F64:
    """The hand's control point (3,) in the hand frame while it grasps."""
    sk = skeleton(np.array([1.0 if pinch else 0.0]), hand)[0]
    if kind == "index_tip":
        return np.array(sk[10], dtype=np.float64)
    if kind == "pinch":
        return np.array(0.5 * (sk[5] + sk[10]), dtype=np.float64)
    return np.array(sk[PALM], dtype=np.float64)


def joint_rotations(pts: F64) -> F64:
    """OpenXR joint orientations (N, 26, 3, 3) in the hand frame from positions (N, 26, 3)."""
    n = len(pts)
    bone = np.empty_like(pts)
    nxt = _NEXT.copy()
    for i in range(N_HAND_JOINTS):
        if nxt[i] >= 0:
            bone[:, i] = pts[:, nxt[i]] - pts[:, i]
        elif nxt[i] == -1:
            bone[:, i] = np.array([1.0, 0.0, 0.0])  # palm and wrist: along the fingers
    for i in range(N_HAND_JOINTS):
        if nxt[i] == -2:
            bone[:, i] = bone[:, i - 1]
    z = -bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-12)
    dorsal = np.broadcast_to(np.array([0.0, 0.0, 1.0]), z.shape)
    y = dorsal - np.sum(dorsal * z, axis=-1, keepdims=True) * z
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-12)
    x = np.cross(y, z)
    out: F64 = np.stack([x, y, z], axis=-1).reshape(n, N_HAND_JOINTS, 3, 3)
    return out


def _slerp(r0: F64, r1: F64, a: F64) -> F64:
    """Rotation matrices (N, 3, 3) between r0 and r1 (each (N, 3, 3)) at fractions a (N,)."""
    rel = np.swapaxes(r0, -1, -2) @ r1
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(cos)
    axis = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                     rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where(norm > 1e-9, axis / np.maximum(norm, 1e-12), [1.0, 0.0, 0.0])
    th = (ang * a)[:, None, None]
    k = np.zeros((len(a), 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -axis[:, 2], axis[:, 1]
    k[:, 1, 0], k[:, 1, 2] = axis[:, 2], -axis[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -axis[:, 1], axis[:, 0]
    step = np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)
    out: F64 = r0 @ step
    return out


def _blend(a0: F64, a1: F64, s: F64) -> F64:
    """Poses (N, 4, 4) between a0 and a1 (each (N, 4, 4)) at fractions s (N,)."""
    out = np.zeros_like(a0)
    out[:, :3, :3] = _slerp(a0[:, :3, :3], a1[:, :3, :3], s)
    out[:, :3, 3] = a0[:, :3, 3] + s[:, None] * (a1[:, :3, 3] - a0[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def _yaw_frames(forward: F64) -> F64:
    """Rotations (N, 3, 3) with x along the horizontal part of ``forward`` (N, 3), z up."""
    f = forward.copy()
    f[:, 2] = 0.0
    f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-9)
    z = np.broadcast_to([0.0, 0.0, 1.0], f.shape)
    out: F64 = np.stack([f, np.cross(z, f), z], axis=-1)
    return out


# ---- true poses -------------------------------------------------------------------------
REACH_SPLIT = 0.65  # share of a reach spent getting to the approach point


def _backed_off(hand2world: F64) -> F64:
    """The hand pose ``APPROACH_M`` back out along its z (the grasped surface's normal)."""
    out = hand2world.copy()
    out[:3, 3] += APPROACH_M * hand2world[:3, 2]
    return out


def rest_poses(plan: Plan, hand: int, t: F64) -> F64:
    """hand2world (N, 4, 4) of a hand resting at the person's side, swaying a little."""
    pos, focus = plan.person_at(t)
    yaw = _yaw_frames(focus - pos)
    side = 0.2 if hand == LEFT else -0.2
    phase = 0.0 if hand == LEFT else 1.3
    sway = 0.01 * np.stack([np.sin(0.7 * t + phase), np.sin(0.45 * t + 2 * phase),
                            np.sin(0.3 * t + phase)], axis=1)
    local = np.array([0.28, side, 0.0])
    out = np.zeros((len(t), 4, 4))
    # Fingers forward and tilted 25° down, back of the hand up and outward.
    tilt = np.radians(25.0)
    roll = np.radians(20.0) * (1 if hand == LEFT else -1)
    ry = np.array([[np.cos(tilt), 0, np.sin(tilt)], [0, 1, 0], [-np.sin(tilt), 0,
                                                                np.cos(tilt)]])
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll),
                                                                 np.cos(roll)]])
    out[:, :3, :3] = yaw @ (ry @ rx)
    out[:, :3, 3] = pos + np.einsum("nij,j->ni", yaw, local) + sway
    out[:, 3, 3] = 1.0
    return out


def true_hand(plan: Plan, hand: int, t: F64, pinch_on: bool) -> tuple[F64, F64, F64]:
    """True hand2world (N, 4, 4), pinch amount (N,) and control point (N, 3; NaN outside
    contact) of one hand at times t (N,) s."""
    h = rest_poses(plan, hand, t)
    pinch = np.zeros(len(t))
    ctrl = np.full((len(t), 3), np.nan)
    if len(t) == 0:
        return h, pinch, ctrl
    t_lo, t_hi = float(t.min()), float(t.max())
    b2w = plan.base2world
    for pg in plan.gestures:
        g = pg.gesture
        if g.hand != hand or g.end_s < t_lo or g.start_s > t_hi:
            continue
        reach = (t >= g.start_s) & (t < g.contact_s)
        touch = (t >= g.contact_s) & (t <= g.release_s)
        leave = (t > g.release_s) & (t < g.end_s)
        if np.any(touch):
            q = plan.joints_at(t[touch])
            l2w = b2w @ plan.robot.link_pose(q, g.link)
            move = l2w @ np.linalg.inv(pg.contact_link2world)
            h[touch] = move @ pg.contact_hand2world
            ctrl[touch] = l2w[:, :3, :3] @ pg.control_link + l2w[:, :3, 3]
            pinch[touch] = 1.0
        if np.any(reach):
            # Reach to 12 cm off the grasp, then straight in along the surface normal.
            pre = _backed_off(pg.contact_hand2world)
            frac = (t[reach] - g.start_s) / g.reach_s
            first = frac < REACH_SPLIT
            start = rest_poses(plan, hand, np.array([g.start_s]))
            poses = np.empty((int(reach.sum()), 4, 4))
            a1 = minjerk(frac[first] / REACH_SPLIT)
            poses[first] = _blend(np.repeat(start, first.sum(), 0),
                                  np.repeat(pre[None], first.sum(), 0), a1)
            a2 = minjerk((frac[~first] - REACH_SPLIT) / (1.0 - REACH_SPLIT))
            poses[~first] = _blend(np.repeat(pre[None], (~first).sum(), 0),
                                   np.repeat(pg.contact_hand2world[None], (~first).sum(), 0), a2)
            h[reach] = poses
            pinch[reach] = np.clip((frac - 0.5) / 0.5, 0.0, 1.0)
        if np.any(leave):
            q = plan.joints_at(np.array([g.release_s]))
            l2w = b2w @ plan.robot.link_pose(q, g.link)
            released = (l2w @ np.linalg.inv(pg.contact_link2world) @ pg.contact_hand2world)[0]
            post = _backed_off(released)
            frac = (t[leave] - g.release_s) / g.leave_s
            first = frac < 1.0 - REACH_SPLIT
            end = rest_poses(plan, hand, np.array([g.end_s]))
            poses = np.empty((int(leave.sum()), 4, 4))
            a1 = minjerk(frac[first] / (1.0 - REACH_SPLIT))
            poses[first] = _blend(np.repeat(released[None], first.sum(), 0),
                                  np.repeat(post[None], first.sum(), 0), a1)
            a2 = minjerk((frac[~first] - (1.0 - REACH_SPLIT)) / REACH_SPLIT)
            poses[~first] = _blend(np.repeat(post[None], (~first).sum(), 0),
                                   np.repeat(end, (~first).sum(), 0), a2)
            h[leave] = poses
            pinch[leave] = np.clip(1.0 - frac / 0.5, 0.0, 1.0)
    if not pinch_on:
        pinch[:] = 0.0
    return h, pinch, ctrl


# ---- faults -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Faults:
    """Dropout intervals [start, end) s per hand, and glitch frames (time s, offset m)."""

    dropouts: tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]
    glitches: tuple[tuple[tuple[float, F64], ...], tuple[tuple[float, F64], ...]]


def _merge(intervals: list[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return tuple(out)


def make_faults(cfg: SimulateConfig, plan: Plan, rng: np.random.Generator) -> Faults:
    """Random and scripted dropouts and glitches for the whole recording."""
    script = plan.script
    dur = script.duration_s
    dt = 0.05
    steps = np.arange(0.0, dur, dt)
    drops: list[list[tuple[float, float]]] = [[], []]
    glitches: list[list[tuple[float, F64]]] = [[], []]
    hands = (RIGHT,) if script.hands == 1 else (LEFT, RIGHT)
    scale = script.fault_scale if script.random_faults else 0.0
    for hand in (LEFT, RIGHT):
        # Draw for both hands always, so one hand's faults do not depend on the other's.
        factor = np.ones(len(steps))
        for pg in plan.gestures:
            g = pg.gesture
            if g.hand != hand:
                continue
            near = (steps >= g.contact_s - 0.3) & (steps <= g.release_s + 0.3)
            f = cfg.near_robot_factor * (cfg.dark_surface_factor if pg.dark else 1.0)
            factor[near] = f
        u = rng.random((3, len(steps)))
        for kind, rate, (lo, hi) in ((0, cfg.dropout_rate_per_min, cfg.dropout_short_s),
                                     (1, cfg.long_dropout_rate_per_min, cfg.dropout_long_s)):
            p = rate * scale * factor * dt / 60.0
            starts = steps[u[kind] < p]
            lengths = rng.uniform(lo, hi, len(starts))
            if hand in hands:
                drops[hand] += [(float(s), float(min(s + d, dur))) for s, d in
                                zip(starts, lengths, strict=True)]
        p_glitch = cfg.glitch_rate_per_min * scale * dt / 60.0
        times = steps[u[2] < p_glitch] + rng.uniform(0.0, dt, int(np.sum(u[2] < p_glitch)))
        dirs = rng.normal(size=(len(times), 3))
        dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-9)
        sizes = cfg.glitch_size_m * rng.uniform(0.5, 1.5, len(times))
        if hand in hands:
            glitches[hand] += [(float(t), d * s) for t, d, s in zip(times, dirs, sizes,
                                                                    strict=True)]
    for d in script.dropouts:
        drops[d.hand].append((d.start_s, min(d.start_s + d.duration_s, dur)))
    for gl in script.glitches:
        glitches[gl.hand].append((gl.t_s, np.asarray(gl.offset_m, float)))
    return Faults((_merge(drops[0]), _merge(drops[1])),
                  (tuple(sorted(glitches[0], key=lambda x: x[0])),
                   tuple(sorted(glitches[1], key=lambda x: x[0]))))


@dataclass(frozen=True)
class Drift:
    """A slow tracking error per hand: per axis a sum of sinusoids (std ``sigma`` m)."""

    freq: F64   # (2, 3, K) Hz
    phase: F64  # (2, 3, K) rad
    amp: float

    @staticmethod
    def make(cfg: SimulateConfig, rng: np.random.Generator, k: int = 8) -> Drift:
        f_c = 1.0 / (2.0 * np.pi * cfg.hand_noise_tau_s)
        return Drift(rng.uniform(0.3, 1.7, (2, 3, k)) * f_c,
                     rng.uniform(0.0, 2 * np.pi, (2, 3, k)), cfg.hand_noise_m * np.sqrt(2.0 / k))

    def at(self, hand: int, t: F64) -> F64:
        """Offsets (N, 3) m at times t (N,) s."""
        arg = 2 * np.pi * t[:, None, None] * self.freq[hand][None] + self.phase[hand][None]
        out: F64 = self.amp * np.sin(arg).sum(axis=-1)
        return out


# ---- the recorded chunk -------------------------------------------------------------------
def frame_times_ns(duration_s: float, rate_hz: float, jitter_ms: float = 0.0,
                   rng: np.random.Generator | None = None) -> NDArray[np.int64]:
    """Frame time stamps (N,) int64 ns from 0, at ``rate_hz``, spanning ``duration_s``;
    every stamp after the first moved by up to ±``jitter_ms`` (uniform), as a headset's
    clock delivers them."""
    n = int(np.floor(duration_s * rate_hz)) + 1
    t = np.arange(n) * (1e9 / rate_hz)
    if jitter_ms > 0 and rng is not None and n > 1:
        t[1:] += rng.uniform(-jitter_ms, jitter_ms, n - 1) * 1e6
        t[-1] = min(t[-1], duration_s * 1e9)
    out: NDArray[np.int64] = np.rint(t).astype(np.int64)
    return out


@dataclass
class HandChunk:
    """Recorded hands for a run of frames (shapes as in HandTrack) plus the truth."""

    position: NDArray[np.float32]
    orientation: NDArray[np.float32]
    radius: NDArray[np.float32]
    flags: NDArray[np.uint8]
    control_truth: F64  # (N, 2, 3) true control point during contact, NaN elsewhere


def record_chunk(cfg: SimulateConfig, plan: Plan, faults: Faults, drift: Drift,
                 t_ns: NDArray[np.int64], rng: np.random.Generator) -> HandChunk:
    """What the headset records of both hands at frames ``t_ns`` (N,)."""
    n = len(t_ns)
    t = t_ns / 1e9
    t_seen = np.maximum(t - cfg.latency_ms / 1e3, 0.0)
    pos = np.full((n, 2, N_HAND_JOINTS, 3), np.nan, np.float32)
    ori = np.full((n, 2, N_HAND_JOINTS, 4), np.nan, np.float32)
    rad = np.zeros((n, 2, N_HAND_JOINTS), np.float32)
    flags = np.zeros((n, 2, N_HAND_JOINTS), np.uint8)
    ctrl = np.full((n, 2, 3), np.nan)
    hands = (RIGHT,) if plan.script.hands == 1 else (LEFT, RIGHT)
    jitter = rng.normal(0.0, cfg.hand_jitter_m, (2, n, N_HAND_JOINTS, 3))
    invalid = rng.random((2, n, N_HAND_JOINTS)) < cfg.invalid_joint_fraction
    invalid[:, :, PALM] = False
    for hand in (LEFT, RIGHT):
        _, _, ctrl[:, hand] = true_hand(plan, hand, t, cfg.pinch)
        if hand not in hands:
            continue
        h2w, pinch, _ = true_hand(plan, hand, t_seen, cfg.pinch)
        local = skeleton(pinch, hand)
        rot_local = joint_rotations(local)
        world = np.einsum("nij,nkj->nki", h2w[:, :3, :3], local) + h2w[:, None, :3, 3]
        world += drift.at(hand, t)[:, None, :] + jitter[hand]
        for tg, off in faults.glitches[hand]:
            i = int(np.searchsorted(t, tg))
            if 0 <= i < n and abs(t[i] - tg) < 1.0 / cfg.hand_rate_hz:
                world[i] += off
        rot = np.einsum("nij,nkjl->nkil", h2w[:, :3, :3], rot_local)
        quat = quat_from_matrix(rot)
        tracked = np.ones(n, bool)
        for a, b in faults.dropouts[hand]:
            tracked[(t >= a) & (t < b)] = False
        ok = tracked[:, None] & ~invalid[hand]
        pos[:, hand] = np.where(ok[..., None], world, np.nan)
        ori[:, hand] = np.where(ok[..., None], quat, np.nan)
        rad[:, hand] = np.where(ok, RADIUS[None], 0.0)
        flags[:, hand] = np.where(ok, ALL_VALID, 0)
    return HandChunk(pos, ori, rad, flags, ctrl)


def head_chunk(cfg: SimulateConfig, plan: Plan, t_ns: NDArray[np.int64]) -> tuple[
        NDArray[np.float32], NDArray[np.float32]]:
    """Head positions (N, 3) and orientations (N, 4 xyzw) at frames ``t_ns``."""
    t = t_ns / 1e9
    pos, focus = plan.person_at(t)
    head = pos.copy()
    # Bending for a low grasp lowers the head by most of what it lowers the hand.
    head[:, 2] = cfg.head_height_m - 0.8 * (REST_HEIGHT_M - pos[:, 2]) + 0.01 * np.sin(1.9 * t)
    fwd = focus - head
    fwd /= np.maximum(np.linalg.norm(fwd, axis=1, keepdims=True), 1e-9)
    left = np.cross([0.0, 0.0, 1.0], fwd)
    left /= np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-9)
    up = np.cross(fwd, left)
    rot = np.stack([fwd, left, up], axis=-1)
    return head.astype(np.float32), quat_from_matrix(rot).astype(np.float32)
