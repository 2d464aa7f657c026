"""Hands as fast as real ones (the simulator's fast-push and release-while-moving): every
release stops the grasped point within the documented distance, and the target never
leads the commanded robot by more than the bound."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.pipeline import guide_session
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_ground_truth
from hgcli.sim import SimulateConfig, simulate

ROBOT = load_robot("kr5_arc")


def _hand_speeds(gt: object) -> np.ndarray:
    t = gt.target_t_ns * 1e-9                       # type: ignore[attr-defined]
    p = gt.target_path                              # type: ignore[attr-defined]
    dt = np.diff(t)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(dt, 1e-9)
    return v[(dt < 0.05) & (v > 0.01)]              # moving, within a contact


@pytest.mark.parametrize("scenario", ["fast-push", "release-while-moving"])
@pytest.mark.parametrize("release_speed", [0.3, 1.5])
def test_every_release_stops_within_the_documented_distance(
        tmp_path: Path, scenario: str, release_speed: float) -> None:
    out = simulate(SimulateConfig(scenario=scenario, seed_rng=5), tmp_path / scenario)
    gt = load_ground_truth(out)
    assert gt is not None
    v = _hand_speeds(gt)
    assert 0.1 <= float(np.median(v)) <= 0.35 and v.max() >= 0.5   # as real hands move
    # the truth says where each grasped point is when its hand lets go
    assert all(len(c.rest_point) == 3 for c in gt.contacts)
    cfg = GuideConfig(release_speed_m_s=release_speed)
    traj = guide_session(out, cfg, base2world=gt.robot_base2world)
    s = traj.summary
    stops = [e for e in traj.events if e.kind == "release_stop"]
    assert stops and s["release_travel"]["stops"] == len(stops)
    for r in s["release_travel"]["per_stop"]:
        # docs/guide.md: 10 mm + 0.08 s x speed, so 30 mm from the 250 mm/s cap
        assert r["travel_m"] <= 0.010 + 0.08 * r["speed_m_s"], r
        assert r["speed_m_s"] <= cfg.cartesian_speed_limit_m_s
    # recomputed independently: the commanded tool (the fastest point) after each stop
    tool = ROBOT.fk(traj.position)[:, :3, 3]
    for e in stops:
        k0 = int(np.searchsorted(traj.t_ns, e.t_ns))
        moving = np.flatnonzero(np.any(traj.velocity[k0:] != 0.0, axis=1))
        rest = k0 + (int(moving[-1]) + 1 if moving.size else 0)
        nxt = [x.t_ns for x in traj.events if x.kind == "engage" and x.t_ns > e.t_ns]
        if nxt and traj.t_ns[min(rest, len(traj.t_ns) - 1)] > nxt[0]:
            continue  # moved again by a new grasp
        travel = np.sum(np.linalg.norm(np.diff(tool[k0 - 1:rest + 1], axis=0), axis=1))
        assert travel <= 0.030 + 1e-6, (e, travel)
    assert s["lead"]["max_lead_m"] <= cfg.lead_bound_m + 1e-9
    assert s["safety"]["speed_violations"] == 0


def test_a_hand_faster_than_the_cap_reanchors_instead_of_leading(tmp_path: Path) -> None:
    out = simulate(SimulateConfig(scenario="fast-push", seed_rng=5), tmp_path / "fast")
    gt = load_ground_truth(out)
    assert gt is not None
    loose = guide_session(out, GuideConfig(release_speed_m_s=1.5, lead_bound_m=1.0),
                          base2world=gt.robot_base2world).summary
    bounded = guide_session(out, GuideConfig(release_speed_m_s=1.5),
                            base2world=gt.robot_base2world).summary
    # unbounded, the target runs far ahead of the robot; bounded, the grasp slides
    assert loose["lead"]["max_lead_m"] > 0.05
    assert bounded["lead"]["max_lead_m"] <= 0.02 + 1e-9
    assert bounded["lead"]["reanchors"] > 0
    per = bounded["lead"]["per_engagement"]
    assert sum(e["reanchors"] for e in per) == bounded["lead"]["reanchors"]
    assert all(e["lead_p95_m"] <= 0.02 + 1e-9 for e in per)


def test_a_pinch_session_that_never_engages_says_how_close_the_tips_came(
        tmp_path: Path) -> None:
    import shutil

    from hgcli.guidance.pipeline import pinch_hint
    from hgcli.session.model import THUMB_TIP
    from tests.guidance.streams import frame_times, hands_from_points

    pts = np.tile([0.5, 0.0, 1.0], (30, 1))
    hands = hands_from_points(frame_times(30), pts)
    pos = hands.position.copy()
    gap = 0.06 - 0.001 * np.arange(30)            # closes from 60 to 31 mm
    pos[:, 1, THUMB_TIP, 0] += gap
    import dataclasses

    hint = pinch_hint(dataclasses.replace(hands, position=pos), GuideConfig(engage="pinch"))
    assert hint["closest_m"] == pytest.approx(0.031, abs=1e-6)
    assert "no closer than 31 mm" in hint["hint"] and "20 mm" in hint["hint"]
    # end to end: the shipped session, guided by pinch, never engages and says why
    d = tmp_path / "s"
    shutil.copytree(Path(__file__).resolve().parents[2] / "sessions" / "kr5_push_a1", d)
    gt = load_ground_truth(d)
    assert gt is not None
    s = guide_session(d, GuideConfig(engage="pinch"), base2world=gt.robot_base2world).summary
    assert s["engaged_share"] == 0.0
    assert any(w.startswith("pinch: the thumb and index tips came no closer than")
               for w in s["warnings"]), s["warnings"]
