"""``guide_session``: a session directory in, the trajectory artifact out (not saved).

Loads and checks its inputs through the drivers' one setup (:mod:`hgcli.guidance.setup`:
the registration gate, the joint checks, the solver and its hooks), runs the offline driver,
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
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.offline import OfflineResult, run_offline
from hgcli.guidance.safety import check_commands
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import Event, Trajectory
from hgcli.session.model import HandTrack

SPEED_LIMITED_SHARE = 0.97     # a command this close to the speed cap is speed limited
EVENT_GAP_NS = 250_000_000


def guide_session(session_dir: Path | str, cfg: GuideConfig, *,
                  base2world: ArrayLike | None = None,
                  robot: RobotModel | None = None) -> Trajectory:
    """Guide the session's robot by its recorded hands; the caller saves the result."""
    from hgcli.guidance.setup import load_inputs
    from hgcli.session.artifacts import load_ground_truth

    started = time.perf_counter()
    inp = load_inputs(session_dir, cfg, base2world=base2world, robot=robot)
    d, model, b2w, solver, hooks = (inp.session_dir, inp.model, inp.base2world, inp.solver,
                                    inp.hooks)
    loaded = started + inp.load_s
    res = run_offline(model, b2w, cfg, inp.session.hands, inp.q0, solver=solver,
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
    warnings = list(inp.warnings)
    summary = _summary(res, events, report.to_dict(), cfg, warnings)
    if cfg.engage == "pinch":
        summary["pinch"] = pinch_hint(inp.session.hands, cfg)
        if summary["engaged_share"] == 0.0:
            warnings.append(summary["pinch"]["hint"])
    summary.update(hooks.summary(events))
    summary["release_travel"] = release_summary(model, solver.zones, b2w, res)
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
        registration_sha256=inp.registration_sha256,
    )


def release_summary(model: RobotModel, zones: ZoneSet, b2w: F64,
                    res: OfflineResult) -> dict[str, Any]:
    """The ``release_travel`` block: how far the grasped point went after each release
    stop, against the documented bound (:mod:`hgcli.guidance.release`)."""
    from hgcli.guidance.release import release_travels

    travels = release_travels(model, zones, b2w, res)
    return {
        "stops": len(travels),
        "max_travel_m": max((r["travel_m"] for r in travels), default=0.0),
        "within_bound": all(r["travel_m"] <= r["bound_m"] for r in travels),
        "per_stop": travels,
    }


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
