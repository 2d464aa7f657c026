"""End-effector drag: the grasped point follows the hand, by damped least-squares IK.

A hand that grasps the tool moves a Cartesian target (the grasped point plus the hand's
displacement times the gain); every hand frame the whole chain takes one damped
least-squares (DLS) step toward that target. Everything here is in the robot's base frame.

Singularity handling (thresholds in :class:`EeDragConfig`, defaults measured on the KR 5):

- **Two tasks**: the grasped point's position first, the tool orientation second, in the
  joint motions the position leaves free (task priority, Nakamura). A wrist singularity
  (the KR 5's A5 = 0) then costs a little orientation, never the drag.
- **Damping** ``λ`` of each task grows as the smallest singular value ``σ_min`` of its
  Jacobian falls below ``sigma_damping``: ``λ² = λ_max² (1 − (σ_min / sigma_damping)²)``
  (Nakamura & Hanafusa; Chiaverini). The step is bounded by ``|e| / (2 λ)`` there.
- **Slow-down and stop** as MoveIt Servo does: the condition number ``κ = σ_max / σ_min``
  of the position Jacobian is computed every step; when the commanded motion goes
  *toward* the singularity (a small step along it raises ``κ``) and ``κ`` exceeds
  ``cond_slowdown`` (20) the step is scaled down linearly, reaching zero at ``cond_stop``
  (60). Over random KR 5 poses κ has median 6, 95th percentile 21: the band is the edge
  of the workspace (a stretched or folded arm). Motion away from the singularity is never
  slowed, so the user can always back out.
- **A speed budget for the orientation** (with the zones' check points and the planned
  Cartesian speed given): the orientation step is scaled so that no link point moves
  faster than ``orientation_speed_share`` of that speed. At the KR 5's A5 = 0 wrist a held
  orientation otherwise asks for a wrist flip that the command generator's speed limit
  pays for by slowing the whole motion, the grasped point included.

Angular rows of the Jacobian are multiplied by ``characteristic_length`` (m), so that
orientation errors are in metres like position errors. On a redundant chain (more joints
than task rows) a null-space motion pushes the joints toward the middle of their ranges
without moving the tool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import F64
from hgcli.frames import matrix_from_quat, matrix_from_rotvec, rotvec_from_matrix
from hgcli.guidance.config import EeDragConfig
from hgcli.robot.model import RobotModel

if TYPE_CHECKING:
    from hgcli.guidance.types import EeRequest
    from hgcli.session.artifacts import Event

# Frame durations (s) the hook assumes for the orientation's speed budget.
FIRST_FRAME_S, MIN_FRAME_S, MAX_FRAME_S = 1.0 / 60.0, 1.0 / 240.0, 0.05
# Stand-ins for the compiled kernel's unused inputs (it only reads them).
_EYE3, _ZERO3 = np.eye(3), np.zeros(3)


@dataclass(frozen=True)
class EeStep:
    """One DLS step: ``q`` (n,) the new joint target, ``scale`` the singularity slow-down
    applied (1 none, 0 stopped), ``cond`` the condition number, ``sigma_min`` the smallest
    singular value, ``damping`` λ, ``error_m`` the position error before the step (m), ``limited``
    the joints that were held at a limit."""

    q: F64
    scale: float
    cond: float
    sigma_min: float
    damping: float
    error_m: float
    limited: NDArray[np.bool_]


class ChainKinematics:
    """Forward kinematics of ONE configuration with few numpy calls.

    ``RobotModel`` is vectorised over leading dimensions and pays for that in per-call
    overhead; a per-frame solver needs one configuration at a time, and on this machine
    each numpy call costs about 2 µs, so this builds all joint motions in one vectorised
    Rodrigues step and chains them with one matmul per joint (same results as the model).
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.n = robot.dof
        self._origins = np.ascontiguousarray(robot.segment_origins)
        k = robot.axes
        self._axes = k
        self._prismatic = robot.is_prismatic
        # The robot's properties build new arrays per access; a drag per grasp reads these.
        self.lower, self.upper = robot.lower, robot.upper
        kx = np.zeros((self.n, 3, 3))
        kx[:, 0, 1], kx[:, 0, 2] = -k[:, 2], k[:, 1]
        kx[:, 1, 0], kx[:, 1, 2] = k[:, 2], -k[:, 0]
        kx[:, 2, 0], kx[:, 2, 1] = -k[:, 1], k[:, 0]
        self._kx = kx
        self._kk = kx @ kx
        self._revolute = (~self._prismatic).astype(np.float64)
        self._slide = np.where(self._prismatic[:, None], k, 0.0)
        self._motion = np.zeros((self.n, 4, 4))
        self._motion[:, :3, :3] = np.eye(3)
        self._motion[:, 3, 3] = 1.0
        self.rest_frames = self.frames(np.zeros(self.n))

    def segments(self, q: F64) -> F64:
        """segment2base (n + 1, 4, 4) at ``q`` (n,)."""
        theta = q * self._revolute
        m = self._motion.copy()
        m[:, :3, :3] += (np.sin(theta)[:, None, None] * self._kx
                         + (1.0 - np.cos(theta))[:, None, None] * self._kk)
        m[:, :3, 3] = self._slide * q[:, None]
        local = self._origins @ m
        seg = np.empty((self.n + 1, 4, 4))
        seg[0] = np.eye(4)
        cur = seg[0]
        for i in range(self.n):
            cur = cur @ local[i]
            seg[i + 1] = cur
        return seg

    def frames(self, q: F64) -> tuple[F64, F64, F64]:
        """segment2base (n + 1, 4, 4), joint axis origins (n, 3) and unit directions (n, 3)
        in the base frame, at ``q`` (n,)."""
        seg = self.segments(q)
        jf = seg[:-1] @ self._origins
        dirs = (jf[:, :3, :3] @ self._axes[:, :, None])[:, :, 0]
        return seg, jf[:, :3, 3], dirs


def cross_rows(a: F64, b: F64) -> F64:
    """Row-wise cross product of (k, 3) arrays (np.cross is slow for small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class EeDrag:
    """DLS differential IK that drags ``point_in_link`` of ``link`` (default: the tip).

    Use: :meth:`engage` when a hand grasps, then :meth:`step` once per hand frame with the
    hand's position (3,) and orientation (3, 3) in the base frame, :meth:`release` at the end.

    ``compiled`` (default): :meth:`drag` and :meth:`solve` run as one numba kernel
    (:func:`hgcli.guidance.ee_kernels.drag_step`, about 20x faster); ``False`` runs the
    numpy methods below, the oracle the kernel is tested against.
    """

    def __init__(self, robot: RobotModel, cfg: EeDragConfig | None = None, *,
                 link: str | None = None, point_in_link: ArrayLike | None = None,
                 segment: int | None = None, kin: ChainKinematics | None = None,
                 speed_points: tuple[ArrayLike, ArrayLike] | None = None,
                 speed_budget_m_s: float | None = None, compiled: bool = True) -> None:
        self.robot = robot
        self.cfg = cfg or EeDragConfig()
        self.link = link or robot.tip_link
        self.point = (np.zeros(3) if point_in_link is None
                      else np.asarray(point_in_link, np.float64).reshape(3))
        if segment is None:
            self._segment = robot.link_segment[self.link]
            self._offset = robot.link_offset[self.link]
        else:  # the point is given in a chain segment's frame (the solver's grasp_local)
            self._segment = int(segment)
            self._offset = np.eye(4)
        self.kin = kin = kin or ChainKinematics(robot)
        self._axes = kin._axes
        self._prismatic = kin._prismatic
        self._active = np.arange(robot.dof) < self._segment
        self._lin_rev = (~self._prismatic & self._active).astype(np.float64)[:, None]
        self._lin_pri = (self._prismatic & self._active).astype(np.float64)[:, None]
        self._lower = kin.lower + self.cfg.limit_margin_rad
        self._upper = kin.upper - self.cfg.limit_margin_rad
        self._range = np.maximum(kin.upper - kin.lower, 1e-6)
        self._w = np.array([1.0, 1.0, 1.0] + [self.cfg.characteristic_length] * 3)
        # Points whose speed bounds every link point's (ZoneSet.check_points (P, 3) in their
        # segments' frames, check_segment (P,)), and the Cartesian speed the commands are
        # planned for: the orientation task is kept within a share of it (see solve).
        self._speed_pts: F64 | None = None
        self._speed_seg = np.zeros(0, np.int64)
        self.speed_budget_m_s = speed_budget_m_s
        if speed_points is not None:
            pts = np.ascontiguousarray(speed_points[0], np.float64).reshape(-1, 3)
            self._speed_pts = pts
            self._speed_seg = np.ascontiguousarray(speed_points[1], np.int64).reshape(len(pts))
        self.target_p: F64 | None = None
        self.target_r: F64 | None = None
        self._hand_p: F64 | None = None
        self._hand_r: F64 | None = None
        self.frames: tuple[F64, F64, F64] = kin.rest_frames
        self.compiled = compiled
        if compiled:
            from hgcli.guidance.ee_kernels import drag_params, drag_step, grasp_pose

            self._drag_step, self._grasp_pose = drag_step, grasp_pose

            def c64(a: ArrayLike) -> F64:
                return np.ascontiguousarray(a, np.float64)

            self._consts = (
                drag_params(self.cfg), kin._origins, c64(self._axes),
                np.ascontiguousarray(self._prismatic), int(self._segment), c64(self._offset),
                c64(self.point), np.ascontiguousarray(self._active), c64(self._lower),
                c64(self._upper), c64(kin.lower), c64(kin.upper), c64(self._range),
                np.zeros((0, 3)) if self._speed_pts is None else self._speed_pts,
                self._speed_seg)

    # ---- kinematics in one pass --------------------------------------------------------
    def pose_jacobian(self, q: F64) -> tuple[F64, F64, F64]:
        """Grasped point (3,), link rotation (3, 3) and Jacobian (6, n) at ``q`` (n,)."""
        seg, origins, dirs = self.kin.frames(q)
        self.frames = (seg, origins, dirs)   # of the last call, for the speed budget
        pose = seg[self._segment] @ self._offset
        rot = pose[:3, :3]
        p = rot @ self.point + pose[:3, 3]
        jac = np.zeros((6, self.robot.dof))
        jac[:3] = (cross_rows(dirs, p - origins) * self._lin_rev
                   + dirs * self._lin_pri).T
        jac[3:] = (dirs * self._lin_rev).T
        return p, rot, jac

    def point_at(self, q: ArrayLike) -> F64:
        """The grasped point (3,) in the base frame at ``q`` (n,)."""
        return self.pose_jacobian(np.asarray(q, np.float64))[0]

    # ---- the drag --------------------------------------------------------------------
    def engage(self, q: ArrayLike, hand_p: ArrayLike | None = None,
               hand_r: ArrayLike | None = None) -> None:
        """Start a drag: the target is the grasped point and orientation at ``q``."""
        if self.compiled:
            p, r = np.empty(3), np.empty((3, 3))
            self._grasp_pose(np.ascontiguousarray(q, np.float64), *self._consts[1:8], p, r)
        else:
            p, r, _ = self.pose_jacobian(np.asarray(q, np.float64))
        self.target_p, self.target_r = p.copy(), r.copy()
        self._hand_p = None if hand_p is None else np.asarray(hand_p, np.float64).copy()
        self._hand_r = None if hand_r is None else np.asarray(hand_r, np.float64).copy()

    def release(self) -> None:
        self.target_p = self.target_r = self._hand_p = self._hand_r = None

    @property
    def engaged(self) -> bool:
        return self.target_p is not None

    def move_target(self, delta_p: ArrayLike, hand_r: ArrayLike | None, gain: float,
                    p_now: F64, r_now: F64) -> None:
        """Advance the target by the hand's displacement ``delta_p`` (3,) times ``gain`` and,
        with ``follow``, turn it by the hand's rotation since the last frame."""
        assert self.target_p is not None and self.target_r is not None
        self.target_p = self.target_p + gain * np.asarray(delta_p, np.float64)
        if self.cfg.orientation == "follow" and hand_r is not None:
            hr = np.asarray(hand_r, np.float64)
            if self._hand_r is not None:
                delta = rotvec_from_matrix(hr @ self._hand_r.T) * gain
                self.target_r = matrix_from_rotvec(delta) @ self.target_r
            self._hand_r = hr.copy()
        # The grasp slips rather than winding up an offset the arm cannot follow.
        lead = self.target_p - p_now
        dist = float(np.linalg.norm(lead))
        if dist > self.cfg.max_error_m:
            self.target_p = p_now + lead * (self.cfg.max_error_m / dist)
        rot_lead = rotvec_from_matrix(self.target_r @ r_now.T)
        ang = float(np.linalg.norm(rot_lead))
        if ang > self.cfg.max_error_rad:
            self.target_r = matrix_from_rotvec(rot_lead * (self.cfg.max_error_rad / ang)) @ r_now

    def step(self, q: ArrayLike, hand_p: ArrayLike | None = None,
             hand_r: ArrayLike | None = None, *, gain: float = 1.0,
             dt_s: float | None = None) -> EeStep:
        """One hand frame: move the target with the hand (if given), then step toward it."""
        delta = None
        if hand_p is not None and self._hand_p is not None:
            hp = np.asarray(hand_p, np.float64)
            delta = hp - self._hand_p
            self._hand_p = hp.copy()
        return self.drag(q, delta, hand_r, gain=gain, dt_s=dt_s)

    def drag(self, q: ArrayLike, delta_p: ArrayLike | None, hand_r: ArrayLike | None = None,
             *, gain: float = 1.0, dt_s: float | None = None) -> EeStep:
        """One hand frame given the hand's displacement ``delta_p`` (3,) since the last one
        (None: the hand did not move) and its orientation ``hand_r`` (3, 3) or None;
        ``dt_s`` the time since the last frame (for the orientation's speed budget)."""
        assert self.target_p is not None and self.target_r is not None, "engage() first"
        if self.compiled:
            return self._kernel_step(q, self.target_p, self.target_r, dt_s,
                                     move=(delta_p, hand_r, gain))
        qa = np.asarray(q, np.float64).copy()
        p, r, jac = self.pose_jacobian(qa)
        self.move_target(np.zeros(3) if delta_p is None else delta_p, hand_r, gain, p, r)
        return self.solve(qa, self.target_p, self.target_r, first=(p, r, jac), dt_s=dt_s)

    def solve(self, q: F64, target_p: F64, target_r: F64 | None,
              first: tuple[F64, F64, F64] | None = None,
              dt_s: float | None = None) -> EeStep:
        """DLS iterations from ``q`` toward ``target_p`` (3,) and ``target_r`` (3, 3) (None:
        position only), with damping, slow-down, null-space motion and joint limits.

        Two tasks in priority order: the grasped point's position first (damped least
        squares on the 3-row position Jacobian, whose singularities (a stretched or folded
        arm) slow and stop the drag), then the orientation within what the position task
        leaves free (damped on its own): at a wrist singularity, where orientation loses a
        direction, the grasped point still follows the hand and only the held orientation
        gives a little.

        With ``dt_s`` (s, the frame's duration), ``speed_budget_m_s`` and the speed points
        given, the orientation part is also scaled down so that no link point moves
        faster than ``orientation_speed_share`` of the budget: near the KR 5's A5 = 0
        wrist, holding the orientation while the arm turns asks for a wrist flip (A4 and
        A6 counter-rotating at 150 °/s), and the command generator's Cartesian speed limit
        would then slow the *whole* motion, position included (measured: the tool 5 cm
        behind the hand). Priority holds for speed too: the orientation catches up later.

        Compiled, ``first`` is not needed (the kernel's kinematics at ``q`` are its own)."""
        if self.compiled:
            return self._kernel_step(q, target_p, target_r, dt_s)
        cfg = self.cfg
        qa = q.copy()
        scale, cond, smin, lam = 1.0, 1.0, 1.0, 0.0
        limited = np.zeros(self.robot.dof, bool)
        error_m = 0.0
        for it in range(cfg.iterations):
            if it == 0 and first is not None:
                p, r, jac = first        # pose_jacobian(q) was the last kinematics call
            else:
                p, r, jac = self.pose_jacobian(qa)
            frames = self.frames
            e_p = target_p - p
            if it == 0:
                error_m = float(np.sqrt(e_p @ e_p))
            e_o = (cfg.characteristic_length * rotvec_from_matrix(target_r @ r.T)
                   if target_r is not None else None)
            budget = self._step_budget(dt_s)
            dq, lam, cond, smin, toward = self._two_tasks(jac, e_p, e_o, limited, qa, budget,
                                                          frames)
            if it == 0:
                scale = self._singularity_scale(cond, toward)
            dq *= scale
            jw = self._w[:, None] * jac if e_o is not None else jac[:3]
            dq += self._nullspace(jw, qa, limited) * scale
            q_new = qa + dq
            over = (q_new < self._lower) | (q_new > self._upper)
            if np.any(over & ~limited):
                # Hold the joint at its limit and let the rest of the chain do the motion.
                limited |= over
                dq, lam, cond, smin, _ = self._two_tasks(jac, e_p, e_o, limited, qa, budget, frames)
                dq *= scale
                q_new = qa + dq
            qa = np.clip(q_new, np.minimum(self._lower, qa), np.maximum(self._upper, qa))
            if scale == 0.0:
                break
        return EeStep(q=qa, scale=scale, cond=cond, sigma_min=smin, damping=lam,
                      error_m=error_m, limited=limited)

    def _kernel_step(self, q: ArrayLike, target_p: F64, target_r: F64 | None,
                     dt_s: float | None,
                     move: tuple[ArrayLike | None, ArrayLike | None, float] | None = None
                     ) -> EeStep:
        """:meth:`solve` (``move`` None) or :meth:`drag` (``move``: the hand's displacement,
        orientation and the gain) in one call of the compiled kernel."""
        drag_step = self._drag_step
        n = self.robot.dof
        qa = np.ascontiguousarray(q, np.float64)
        # stats: the kernel's S_SCALE, S_COND, S_SIGMA_MIN, S_DAMPING, S_ERROR_M
        q_out, limited, stats = np.empty(n), np.zeros(n, bool), np.empty(5)
        budget = self._step_budget(dt_s)
        budget_m = -1.0 if budget is None else float(budget)
        has_rot = target_r is not None
        eye = _EYE3
        tr = eye if target_r is None else np.ascontiguousarray(target_r, np.float64)
        if move is None:
            drag_step(qa, np.ascontiguousarray(target_p, np.float64), tr, has_rot, False,
                      _ZERO3, 0.0, eye, False, eye, False, budget_m, *self._consts,
                      q_out, limited, stats)
        else:
            delta_p, hand_r, gain = move
            tp, tr = np.array(target_p, np.float64), np.array(tr, np.float64)
            hr = None if hand_r is None else np.ascontiguousarray(hand_r, np.float64)
            prev = self._hand_r
            drag_step(qa, tp, tr, has_rot, True,
                      _ZERO3 if delta_p is None
                      else np.ascontiguousarray(delta_p, np.float64).reshape(3),
                      float(gain), eye if hr is None else hr, hr is not None,
                      eye if prev is None else np.ascontiguousarray(prev, np.float64),
                      prev is not None, budget_m, *self._consts, q_out, limited, stats)
            self.target_p, self.target_r = tp, tr
            if self.cfg.orientation == "follow" and hr is not None:
                self._hand_r = hr.copy()
        scale, cond, smin, lam, error_m = stats.tolist()
        return EeStep(q=q_out, scale=scale, cond=cond, sigma_min=smin, damping=lam,
                      error_m=error_m, limited=limited)

    def _step_budget(self, dt_s: float | None) -> float | None:
        """How far (m) the orientation task may move a link point in one DLS iteration."""
        if (dt_s is None or self.speed_budget_m_s is None or self._speed_pts is None
                or not dt_s > 0):
            return None
        return (self.cfg.orientation_speed_share * self.speed_budget_m_s * float(dt_s)
                / self.cfg.iterations)

    def _speed_share(self, frames: tuple[F64, F64, F64], dq_p: F64, d_o: F64,
                     budget: float) -> float:
        """The largest α in [0, 1] such that ``dq_p + α d_o`` moves no speed point farther
        than ``budget`` (m); 0 when ``dq_p`` alone already does
        (:func:`hgcli.guidance.ee_kernels.orientation_share`)."""
        from hgcli.guidance.ee_kernels import orientation_share

        assert self._speed_pts is not None
        seg, origins, dirs = frames
        return float(orientation_share(seg, origins, dirs, self._prismatic, self._speed_pts,
                                       self._speed_seg, dq_p, d_o, budget))

    def _two_tasks(self, jac: F64, e_p: F64, e_o: F64 | None, frozen: NDArray[np.bool_],
                   q: F64, budget: float | None = None,
                   frames: tuple[F64, F64, F64] | None = None
                   ) -> tuple[F64, float, float, float, bool]:
        """Position task, then orientation in its null space (within the speed ``budget``,
        m per step, if given): dq (n,), λ, κ, σ_min and whether the step goes toward a
        singularity (all of the position task)."""
        mask = (~frozen & self._active).astype(np.float64)[None, :]
        jp = jac[:3] * mask
        dq, lam, cond, smin, vt, rank = self._dls(jp, e_p)
        toward = False
        if cond > self.cfg.cond_slowdown:
            toward = self._toward_singularity(q, dq, cond, mask)
        if e_o is not None:
            # Orientation through the joints the position task leaves free.
            vr = vt[:rank]
            jo = (jac[3:] * self.cfg.characteristic_length) * mask
            jo_free = jo - (jo @ vr.T) @ vr
            d_o, _, _, _, _, _ = self._dls(jo_free, e_o - jo @ dq)
            if budget is not None and frames is not None:
                d_o = d_o * self._speed_share(frames, dq, d_o, budget)
            dq = dq + d_o
        return dq, lam, cond, smin, toward

    def _dls(self, j: F64, e: F64) -> tuple[F64, float, float, float, F64, int]:
        """Damped least squares step for ``j`` (m, n), ``e`` (m,): dq (n,), λ, κ, σ_min,
        the right singular vectors (m, n) and the numerical rank."""
        u, s, vt = np.linalg.svd(j, full_matrices=False)
        smin, smax = float(s[-1]), float(s[0])
        cond = smax / smin if smin > 1e-12 else float("inf")
        sd = self.cfg.sigma_damping
        lam2 = self.cfg.damping_max ** 2 * (1.0 - (smin / sd) ** 2) if smin < sd else 0.0
        denom = s * s + lam2
        coeff = np.divide(s, denom, out=np.zeros_like(s), where=denom > 1e-24)
        dq = vt.T @ (coeff * (u.T @ e))
        rank = int(np.sum(s > 1e-9 * max(smax, 1e-12)))
        return dq, float(np.sqrt(lam2)), cond, smin, vt, rank

    def _toward_singularity(self, q: F64, dq: F64, cond: float, mask: F64) -> bool:
        """Whether the step ``dq`` raises the position Jacobian's condition number.

        MoveIt Servo decides by the sign of the command along the last left singular
        vector, after probing which way along it κ grows; that vector is not defined by
        the motion at an exact singularity, so here the step itself is evaluated: κ after
        a small step in its direction against κ now. Same intent: slow only the motion
        that goes deeper, never the one that leads out."""
        step = float(np.max(np.abs(dq)))
        if step < 1e-12:
            return False
        probe = dq * min(1.0, 0.01 / step)
        _, _, jac = self.pose_jacobian(q + probe)
        s2 = np.linalg.svd(jac[:3] * mask, compute_uv=False)
        cond2 = s2[0] / s2[-1] if s2[-1] > 1e-12 else float("inf")
        return bool(cond2 > cond)

    def _singularity_scale(self, cond: float, toward: bool) -> float:
        lo, hi = self.cfg.cond_slowdown, self.cfg.cond_stop
        if not toward or cond <= lo:
            return 1.0
        if cond >= hi:
            return 0.0
        return float((hi - cond) / (hi - lo))

    def _nullspace(self, jw: F64, q: F64, frozen: NDArray[np.bool_]) -> F64:
        """A step (n,) toward the middle of the joint ranges, projected into the null space
        of the task Jacobian (exact pseudo-inverse projector): the tool does not move."""
        n_free = int(np.sum(~frozen & self._active))
        if self.cfg.nullspace_gain == 0.0 or n_free <= jw.shape[0]:
            return np.zeros(self.robot.dof)
        j = jw * (~frozen & self._active)[None, :]
        _, s, vt = np.linalg.svd(j, full_matrices=True)
        rank = int(np.sum(s > 1e-6 * max(s[0], 1e-12)))
        null = vt[rank:]
        # Zghal's joint-limit index H = Σ range² / (4 (u − q)(q − l)): 1 at mid-range,
        # unbounded at a limit, so its gradient pushes hardest on the joint nearest a limit.
        lo = np.maximum(q - self.robot.lower, 1e-6)
        hi = np.maximum(self.robot.upper - q, 1e-6)
        grad = self._range ** 2 * (hi - lo) / (4.0 * hi ** 2 * lo ** 2)
        grad = grad * (~frozen & self._active)
        step = null.T @ (null @ grad)
        norm = float(np.linalg.norm(step))
        # At most nullspace_gain × 0.01 rad per step: self-motion never outruns the drag.
        limit = self.cfg.nullspace_gain * 0.01
        if norm > limit:
            step *= limit / norm
        return np.asarray(step, np.float64)


class EeDragHook:
    """The guidance solver's ``ee`` hook: a new :class:`EeDrag` per grasp, fed each frame
    with the filtered hand displacement (base frame) and, for ``follow``, the palm's
    orientation. Events: ``singularity_slowdown`` and ``singularity_stop`` when the
    condition number starts slowing or stops the drag (once per episode).
    """

    def __init__(self, robot: RobotModel, cfg: EeDragConfig, zone_links: tuple[str, ...],
                 world2base: ArrayLike, checker: Any = None, *,
                 speed_points: tuple[ArrayLike, ArrayLike] | None = None,
                 speed_budget_m_s: float | None = None, compiled: bool = True) -> None:
        self.robot = robot
        self.compiled = compiled
        # ZoneSet.check_points / check_segment and speed_margin × the Cartesian limit: the
        # orientation task's speed budget (EeDrag.solve); None: no budget.
        self.speed_points = speed_points
        self.speed_budget_m_s = speed_budget_m_s
        self._t_prev: int | None = None
        self._kin = ChainKinematics(robot)
        # Load (or compile) the kernels now, not in the first frame of a live drag.
        warm = EeDrag(robot, cfg, speed_points=speed_points, compiled=compiled, kin=self._kin,
                      speed_budget_m_s=None if speed_points is None else 1.0)
        q0 = np.zeros(robot.dof)
        warm.engage(q0, np.zeros(3), np.eye(3))
        warm.drag(q0, np.full(3, 1e-3), np.eye(3), dt_s=MIN_FRAME_S)
        self.checker = checker  # a CollisionChecker: results are cut back at the margin
        self._clear: Any = None
        self.cfg = cfg
        self.zone_links = zone_links
        self.world2base_r = np.asarray(world2base, np.float64)[:3, :3]
        self.drag: EeDrag | None = None
        self.last: EeStep | None = None
        self._key = (-1, -1)
        self._state = "free"

    def __call__(self, request: EeRequest) -> tuple[F64, list[Event]]:
        from hgcli.session.artifacts import Event

        req = request
        key = (int(req.hand), int(req.engage_seq))
        if key != self._key or self.drag is None:
            segment = self.robot.link_segment[self.zone_links[int(req.link)]]
            self.drag = EeDrag(self.robot, self.cfg, segment=segment,
                               point_in_link=req.grasp_local, kin=self._kin,
                               speed_points=self.speed_points,
                               speed_budget_m_s=self.speed_budget_m_s,
                               compiled=self.compiled)
            self.drag.engage(req.q, hand_r=self._palm(req.orientation))
            self._key = key
            self._t_prev = None
        hand_r = self._palm(req.orientation) if self.cfg.orientation == "follow" else None
        # The frame's duration for the speed budget: the first moving frame of a grasp
        # follows the engage frame, which the hook does not see; assume 60 Hz (the
        # smaller step, so the budget errs on the slow side), and never more than 50 ms.
        dt = FIRST_FRAME_S if self._t_prev is None else (int(req.t_ns) - self._t_prev) * 1e-9
        self._t_prev = int(req.t_ns)
        step = self.drag.drag(req.q, np.asarray(req.current) - np.asarray(req.previous),
                              hand_r, gain=float(req.gain),
                              dt_s=min(max(dt, MIN_FRAME_S), MAX_FRAME_S))
        self.last = step
        q_out = step.q
        events = []
        if self.checker is not None:
            verdict = self.checker.check(np.asarray(req.q, np.float64), q_out, self._clear)
            self._clear = verdict.clearance
            q_out = verdict.q
            if verdict.status == "stop" and self._state != "collision":
                events.append(Event(int(req.t_ns), "collision_stop", int(req.hand),
                                    verdict.clearance.link,
                                    f"drag cut back {verdict.clearance.distance * 1e3:.0f} mm "
                                    f"from {verdict.clearance.other}"))
                self._state = "collision"
                return q_out, events
        state = "stop" if step.scale == 0.0 else "slow" if step.scale < 1.0 else "free"
        if state not in (self._state, "free"):
            kind = "singularity_stop" if state == "stop" else "singularity_slowdown"
            events.append(Event(int(req.t_ns), kind, int(req.hand),
                                self.zone_links[int(req.link)],
                                f"condition number {step.cond:.0f}"))
        self._state = state
        return q_out, events

    def _palm(self, orientation: Any) -> F64 | None:
        if orientation is None:
            return None
        quat = np.asarray(orientation, np.float64)[0]
        x, y, z, w = quat.tolist()
        norm = math.sqrt(x * x + y * y + z * z + w * w)  # not finite if any part is not
        if not math.isfinite(norm) or norm < 0.5:
            return None
        out: F64 = self.world2base_r @ matrix_from_quat(quat)
        return out
