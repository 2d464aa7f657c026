"""``guide_session``: a session directory in, the trajectory artifact out (not saved).

Reads the session and its registration (or takes an explicit base pose), loads the robot
the session names, checks that its joints match the session's, runs the offline driver,
checks the commands against every limit (refusing to return an unsafe trajectory), and
summarises: counts, speeds, timing, and fidelity when the session has ground truth.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hgcli.config import config_to_dict
from hgcli.errors import GuidanceError
from hgcli.frames import check_transform
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.offline import OfflineResult, run_offline
from hgcli.guidance.safety import check_commands
from hgcli.guidance.solver import GuidanceSolver
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import Event, Trajectory
from hgcli.session.model import HandTrack

SPEED_LIMITED_SHARE = 0.97     # a command this close to the speed cap is speed limited
EVENT_GAP_NS = 250_000_000


def guide_session(session_dir: Path | str, cfg: GuideConfig, *,
                  base2world: ArrayLike | None = None,
                  robot: RobotModel | None = None) -> Trajectory:
    """Guide the session's robot by its recorded hands; the caller saves the result."""
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import (
        load_ground_truth,
        load_registration,
        registration_sha256,
    )
    from hgcli.session.store import load_session

    started = time.perf_counter()
    d = Path(session_dir)
    cfg.validate()
    warnings: list[str] = []
    if base2world is None:
        reg = load_registration(d)
        b2w = reg.robot_base2world
        reg_sha = registration_sha256(d) or ""
        if not reg.success:
            # Guiding from a pose the registration itself rejected would move a real robot
            # by a hand that is not where the robot thinks it is.
            reasons = "; ".join(str(r) for r in reg.verdict.get("reasons", [])) or "no reason"
            raise GuidanceError(
                f"{d}: the registration failed ({reasons}), so the robot's place is unknown",
                hint="run 'hgcli register' again (e.g. --method global), or pass --base-pose")
    else:
        b2w = check_transform(base2world, "the base pose")
        reg_sha = ""
    session = load_session(d)
    man = session.manifest
    model = robot or load_robot(man.robot)
    if len(man.joint_names) != model.dof:
        raise GuidanceError(
            f"{d}: the session records {len(man.joint_names)} joints "
            f"({', '.join(man.joint_names)}) but robot {model.name!r} has {model.dof} "
            f"({', '.join(model.joint_names)})",
            hint="guide the session with the robot it was recorded with")
    if tuple(man.joint_names) != model.joint_names:
        warnings.append("the session's joint names differ from the robot's; matched by order")
    q0 = np.asarray(man.joints_at_seed, dtype=np.float64)
    if len(q0) != model.dof:
        raise GuidanceError(f"{d}: joints_at_seed has {len(q0)} values, the robot "
                            f"{model.dof} joints")
    if not model.within_limits(q0, tol=1e-6):
        raise GuidanceError(f"{d}: the joint values at seed time are outside the robot's "
                            "limits", hint="check session.toml [robot] joints_at_seed")
    q0 = np.clip(q0, model.lower, model.upper)
    loaded = time.perf_counter()
    if len(session.hands) == 0:
        raise GuidanceError(f"{d}: the session has no hand frames")
    solver = GuidanceSolver(model, b2w, cfg, q0)
    from hgcli.guidance.hooks import attach_hooks  # issue 7: scaling, ee drag, collision

    hooks = attach_hooks(solver, cfg, mesh=session.mesh, q_seed=q0,
                         t0_ns=int(session.hands.t_ns[0]))
    warnings += hooks.start_warnings(q0)
    res = run_offline(model, b2w, cfg, session.hands, q0, solver=solver,
                      speed_scaler=hooks.scaler)
    computed = time.perf_counter()
    report = check_commands(model, solver.zones, cfg, res.position, res.velocity,
                            res.acceleration)
    if not report.ok:
        raise GuidanceError(
            f"{d}: the commanded trajectory breaks a limit ({report.to_dict()}); "
            "nothing was written", hint="please report this with the session")
    events = sorted(res.events + speed_events(res.t_ns, report.link_speed, cfg)
                    + hooks.events(),
                    key=lambda e: e.t_ns)
    summary = _summary(res, events, report.to_dict(), cfg, warnings)
    if cfg.engage == "pinch":
        summary["pinch"] = pinch_hint(session.hands, cfg)
        if summary["engaged_share"] == 0.0:
            warnings.append(summary["pinch"]["hint"])
    summary.update(hooks.summary(events))
    from hgcli.guidance.release import release_travels

    travels = release_travels(model, solver.zones, b2w, res)
    summary["release_travel"] = {
        "stops": len(travels),
        "max_travel_m": max((r["travel_m"] for r in travels), default=0.0),
        "within_bound": all(r["travel_m"] <= r["bound_m"] for r in travels),
        "per_stop": travels,
    }
    gt = load_ground_truth(d)
    if gt is not None:
        from hgcli.guidance.fidelity import fidelity

        summary["fidelity"] = fidelity(model, solver.zones, b2w, res, gt)
    summary["timing_s"] = {"load": loaded - started, "guide": computed - loaded,
                           "check": time.perf_counter() - computed}
    return Trajectory(
        joint_names=model.joint_names,
        link_names=solver.zones.link_names,
        rate_hz=1e9 / cfg.cycle_ns,
        t_ns=res.t_ns,
        position=res.position,
        velocity=res.velocity,
        acceleration=res.acceleration,
        gain=res.gain,
        frame_t_ns=res.frames.t_ns,
        frame_target=res.frames.target,
        frame_link=res.frames.link,
        events=tuple(events),
        summary=summary,
        config=config_to_dict(cfg),
        robot_base2world=b2w,
        registration_sha256=reg_sha,
    )


def pinch_hint(hands: HandTrack, cfg: GuideConfig) -> dict[str, Any]:
    """The closest thumb–index tip distance of the recording (m) against the pinch
    threshold, and a line saying what it means (for a pinch session that never engaged)."""
    from hgcli.session.model import INDEX_TIP, POSITION_VALID, THUMB_TIP

    tips = hands.position[:, :, [THUMB_TIP, INDEX_TIP]].astype(np.float64)  # (F, 2, 2, 3)
    valid = np.all((hands.flags[:, :, [THUMB_TIP, INDEX_TIP]] & POSITION_VALID) != 0, axis=2)
    dist = np.linalg.norm(tips[:, :, 0] - tips[:, :, 1], axis=-1)
    dist = np.where(valid & np.isfinite(dist), dist, np.inf)
    closest = float(dist.min()) if dist.size else math.inf
    on = cfg.pinch_on_m
    if not math.isfinite(closest):
        hint = "pinch: no frame tracked both the thumb and the index tip"
    elif closest > on:
        hint = (f"pinch: the thumb and index tips came no closer than {closest * 1e3:.0f} mm "
                f"(a pinch starts under [guide] pinch_on_m = {on * 1e3:.0f} mm); raise "
                "pinch_on_m, or use --engage touch")
    else:
        hint = (f"pinch: the tips came to {closest * 1e3:.0f} mm (under pinch_on_m = "
                f"{on * 1e3:.0f} mm), but never while the hand was inside a zone and "
                "settled")
    return {"closest_m": closest if math.isfinite(closest) else None,
            "pinch_on_m": on, "hint": hint}


def speed_events(t_ns: ArrayLike, link_speed: F64, cfg: GuideConfig) -> list[Event]:
    """``speed_limited`` where commands (at ``t_ns`` (M,), the fastest link point
    ``link_speed`` (M,)) run at the Cartesian cap (rising edges, 0.25 s apart)."""
    cap = cfg.speed_margin * cfg.cartesian_speed_limit_m_s * SPEED_LIMITED_SHARE
    hot = link_speed >= cap
    rising = np.flatnonzero(hot & ~np.concatenate([[False], hot[:-1]]))
    out: list[Event] = []
    last = -EVENT_GAP_NS * 2
    for k in rising:
        t = int(np.asarray(t_ns)[k])
        if t - last >= EVENT_GAP_NS:
            out.append(Event(t, "speed_limited", -1, "",
                             f"{link_speed[k]:.3f} m/s at the cap"))
            last = t
    return out


def _summary(res: OfflineResult, events: list[Event], safety: dict[str, Any],
             cfg: GuideConfig, warnings: list[str]) -> dict[str, Any]:
    fr = res.frames
    engaged: np.ndarray = np.asarray((fr.link >= 0).any(axis=1))
    counts = Counter(e.kind for e in events)
    duration = (float(fr.t_ns[-1] - fr.t_ns[0]) / 1e9) if len(fr.t_ns) > 1 else 0.0
    return {
        "frames": len(fr.t_ns),
        "duration_s": duration,
        "commands": len(res.t_ns),
        "rate_hz": 1e9 / cfg.cycle_ns,
        "engaged_share": float(engaged.mean()) if len(engaged) else 0.0,
        "events": dict(sorted(counts.items())),
        "watchdog_stops": res.watchdog_stops,
        "release_stops": res.release_stops,
        "lead": res.lead,
        "braking_time_bound_s": res.braking_time_bound_s,
        "replans": res.replans,
        "rejected_plans": res.rejected_plans,
        "safety": safety,
        "warnings": warnings,
    }
