"""The one setup every guidance driver goes through before it commands anything.

:func:`load_inputs` reads the session and where the robot stands, loads the robot, and
applies every gate a driver must pass before the first command: the registration's verdict
(a failed registration is refused), the joint checks (the session's joint count must be
the robot's, different names are warned about, seed joints outside the limits are refused,
never clipped), then builds the seed joints ``q0``, the guidance solver with its hooks and
the start warnings. The offline pipeline (``guide``), the soft real-time loop
(``guide --realtime``) and the live drivers to come all start from its
:class:`GuideInputs`, so no driver can skip a check another makes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.errors import GuidanceError
from hgcli.robot.model import F64, RobotModel

if TYPE_CHECKING:
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.hooks import Hooks
    from hgcli.guidance.solver import GuidanceSolver
    from hgcli.session.model import Session

LIMIT_TOL = 1e-6   # rad (m); seed joints this close outside a limit count as on it
# One guide run commands at most this long a recording (10.8 M commands at 250 Hz, about
# 1.5 GB of joint arrays): a session with an absurd time stamp is refused, not allocated.
MAX_SPAN_S = 12 * 3600.0
# A pause in the hands longer than this (ingest's default max_gap_s) is reported: the
# robot stands still through it.
LONG_PAUSE_S = 5.0


@dataclass(frozen=True)
class GuideInputs:
    """Everything a driver needs, checked.

    ``base2world`` (4, 4) the robot base in world; ``registration_sha256`` the registration
    it came from ("" for an explicit base pose); ``q0`` (n,) the seed joints (within the
    limits); ``t0_ns`` the first hand frame's time (0 without frames); ``warnings`` for
    the report; ``load_s`` the seconds spent reading and checking (before the solver).
    """

    session_dir: Path
    session: Session
    model: RobotModel
    base2world: F64
    registration_sha256: str
    q0: F64
    t0_ns: int
    solver: GuidanceSolver
    hooks: Hooks
    warnings: tuple[str, ...]
    load_s: float


def robot_place(session_dir: Path, base2world: ArrayLike | None) -> tuple[F64, str]:
    """The base pose (4, 4) and the SHA-256 of the registration it came from ("" when
    ``base2world`` is given). A registration that failed its own verdict is refused."""
    from hgcli.frames import check_transform
    from hgcli.session.artifacts import load_registration, registration_sha256

    if base2world is not None:
        return check_transform(base2world, "the base pose"), ""
    reg = load_registration(session_dir)
    if not reg.success:
        # Guiding from a pose the registration itself rejected would move a real robot
        # by a hand that is not where the robot thinks it is.
        reasons = "; ".join(str(r) for r in reg.verdict.get("reasons", [])) or "no reason"
        raise GuidanceError(
            f"{session_dir}: the registration failed ({reasons}), so the robot's place is "
            "unknown",
            hint="run 'hgcli register' again (e.g. --method global), or pass --base-pose")
    return reg.robot_base2world, registration_sha256(session_dir) or ""


def check_joints(session_dir: Path, session: Session, model: RobotModel) -> tuple[F64, list[str]]:
    """The seed joints ``q0`` (n,) and warnings, after the joint checks: the session's
    joint count and seed must match the robot's, and the seed must lie within its limits
    (a seed outside them is refused: clipping it would start from a pose nobody saw)."""
    man = session.manifest
    warnings: list[str] = []
    if len(man.joint_names) != model.dof:
        raise GuidanceError(
            f"{session_dir}: the session records {len(man.joint_names)} joints "
            f"({', '.join(man.joint_names)}) but robot {model.name!r} has {model.dof} "
            f"({', '.join(model.joint_names)})",
            hint="guide the session with the robot it was recorded with")
    if tuple(man.joint_names) != model.joint_names:
        warnings.append("the session's joint names differ from the robot's; matched by order")
    q0 = np.asarray(man.joints_at_seed, dtype=np.float64)
    if len(q0) != model.dof:
        raise GuidanceError(f"{session_dir}: joints_at_seed has {len(q0)} values, the robot "
                            f"{model.dof} joints")
    if not model.within_limits(q0, tol=LIMIT_TOL):
        raise GuidanceError(f"{session_dir}: the joint values at seed time are outside the "
                            "robot's limits", hint="check session.toml [robot] joints_at_seed")
    # within the tolerance: onto the limit, so the generator starts inside its bounds
    return np.clip(q0, model.lower, model.upper), warnings


def check_span(session_dir: Path, t_ns: NDArray[np.int64]) -> list[str]:
    """Refuse hand frames ``t_ns`` (N,) spanning more than ``MAX_SPAN_S`` (one line naming
    the longest pause); a warning for a pause longer than ``LONG_PAUSE_S``."""
    from hgcli.session.model import longest_gap

    if len(t_ns) < 2:
        return []
    span_s = (int(t_ns[-1]) - int(t_ns[0])) * 1e-9   # Python ints: no overflow
    i, gap_ns = longest_gap(t_ns)
    gap_s = gap_ns * 1e-9
    if span_s > MAX_SPAN_S:
        raise GuidanceError(f"{session_dir}: the hand frames span {span_s / 3600:,.1f} h "
                            f"(the longest pause, {gap_s:,.1f} s, ends at frame {i}), more "
                            f"than the {MAX_SPAN_S / 3600:g} h one guide run commands; "
                            "nothing was written",
                            hint="re-ingest the recording (ingest refuses long pauses and "
                                 "absurd time stamps), or split it")
    if gap_s > LONG_PAUSE_S:
        return [f"the hands pause {gap_s:,.1f} s before frame {i}: the robot stands still "
                "through it"]
    return []


def load_inputs(session_dir: Path | str, cfg: GuideConfig, *,
                base2world: ArrayLike | None = None, robot: RobotModel | None = None,
                need_hands: bool = True, mmap: bool = True) -> GuideInputs:
    """Load and check what a driver guides from, and build its solver and hooks.

    ``base2world`` replaces the session's registration; ``robot`` the robot it names.
    ``need_hands``: refuse a session without hand frames (a driver replaying them);
    ``mmap``: memory-map the session's arrays (the real-time loop loads them into memory:
    numba compiles read-only arrays apart, which would cost a compile inside the clock).
    Raises :class:`~hgcli.errors.GuidanceError` (or the session's and config's errors)
    with one line saying what to do."""
    from hgcli.guidance.hooks import attach_hooks
    from hgcli.guidance.solver import GuidanceSolver
    from hgcli.robot import load_robot
    from hgcli.session.store import load_session

    started = time.perf_counter()
    d = Path(session_dir)
    cfg.validate()
    b2w, reg_sha = robot_place(d, base2world)
    session = load_session(d, mmap=mmap)
    model = robot or load_robot(session.manifest.robot)
    q0, warnings = check_joints(d, session, model)
    load_s = time.perf_counter() - started
    hands = session.hands
    if need_hands and len(hands) == 0:
        raise GuidanceError(f"{d}: the session has no hand frames",
                            hint="record hands, or feed a live stream with --stream")
    if need_hands:   # a live stream guides by its own frames, not the session's
        warnings += check_span(d, hands.t_ns)
    t0_ns = int(hands.t_ns[0]) if len(hands) else 0
    solver = GuidanceSolver(model, b2w, cfg, q0)
    hooks = attach_hooks(solver, cfg, mesh=session.mesh, q_seed=q0, t0_ns=t0_ns)
    warnings += hooks.start_warnings(q0)
    return GuideInputs(session_dir=d, session=session, model=model, base2world=b2w,
                       registration_sha256=reg_sha, q0=q0, t0_ns=t0_ns, solver=solver,
                       hooks=hooks, warnings=tuple(warnings), load_s=load_s)
