"""Fidelity on the simulator's push scenarios: the grasped point follows the hand.

The targets are median <= 5 mm and p95 <= 15 mm (after the reported lag). The simulator's
tracking noise (a slow drift of 5 mm per axis and 2 mm jitter by default) moves the hand
the headset reports; the drift is real error no guidance can remove. So: with the noise
off, against the truth; with it on, against the hand as tracked (the ground truth knows
the drift), the drift alone reported as the floor against the truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.fidelity import moved_since_engage
from hgcli.guidance.pipeline import guide_session
from hgcli.session.artifacts import load_ground_truth
from hgcli.session.model import PALM
from hgcli.session.store import load_session
from hgcli.sim import SimulateConfig, simulate


@pytest.mark.parametrize("scenario", ["push-a1", "push-a3-forearm"])
def test_push_scenarios_meet_the_fidelity_targets(tmp_path: Path, scenario: str) -> None:
    out = simulate(SimulateConfig(scenario=scenario, duration_s=16.0, seed_rng=3,
                                  hand_noise_m=0.0, hand_jitter_m=0.0), tmp_path / scenario)
    gt = load_ground_truth(out)
    assert gt is not None
    traj = guide_session(out, GuideConfig(), base2world=gt.robot_base2world)
    fid = traj.summary["fidelity"]
    assert fid["engaged_frames"] > 50
    assert fid["median_m"] <= 0.005, fid
    assert fid["p95_m"] <= 0.015, fid
    assert 0.9 <= fid["motion_realised"] <= 1.1, fid
    assert fid["contacts"]["matched"] == fid["contacts"]["scripted"], fid
    assert traj.summary["safety"]["speed_violations"] == 0


def test_recorded_palm_is_truth_plus_the_drift(tmp_path: Path) -> None:
    """The ground truth's drift is what the headset adds: with no latency and no jitter,
    the recorded palm (read from the hand files) is the target path plus the drift."""
    out = simulate(SimulateConfig(scenario="push-a3-forearm", duration_s=16.0, seed_rng=4,
                                  latency_ms=0.0, hand_jitter_m=0.0, glitch_rate_per_min=0.0),
                   tmp_path / "s")
    gt = load_ground_truth(out)
    assert gt is not None and gt.target_drift is not None and gt.target_path is not None
    hands = load_session(out).hands
    rows = np.searchsorted(hands.t_ns, gt.target_t_ns)
    palm = hands.position[rows, gt.target_hand, PALM].astype(np.float64)
    seen = np.isfinite(palm[:, 0])
    assert seen.sum() > 100
    assert np.abs(gt.target_drift).max() > 0.002          # the drift is there
    assert np.allclose(palm[seen], gt.target_path[seen] + gt.target_drift[seen], atol=2e-6)


def test_a_lagging_follower_that_starts_at_engagement_has_no_error() -> None:
    """The hand moves at 0.2 m/s from before it engages; a robot that follows it 150 ms
    late from the moment it engages is a perfect follower: no error at that lag (counting
    the hand's motion before engagement would give 0.2 m/s x 0.15 s = 30 mm)."""
    t_path = np.arange(0, 4_000) * 1e6                                    # 1 ms steps
    path = np.outer(t_path * 1e-9, [0.2, 0.0, 0.0])
    t = np.arange(1_000, 3_000, 16) * 1e6                                 # frames
    anchor = np.full(t.shape, t[0])
    lag = 0.15
    follower = np.interp(np.maximum(t - lag * 1e9, anchor), t_path, path[:, 0])
    follower -= follower[0]
    moved = moved_since_engage(t, anchor, t_path, path, lag)
    assert np.allclose(moved[:, 0], follower, atol=1e-12)
    assert np.allclose(moved[:, 1:], 0.0)
    late = t - anchor > lag * 1e9
    naive = np.interp(t - lag * 1e9, t_path, path[:, 0]) \
        - np.interp(anchor - lag * 1e9, t_path, path[:, 0])
    assert np.allclose(np.abs(naive - follower)[late], 0.2 * lag, atol=1e-9)


@pytest.mark.parametrize(("scenario", "seed"), [("push-a1", 2), ("push-a3-forearm", 1)])
def test_with_tracking_noise_the_robot_follows_the_tracked_hand(tmp_path: Path,
                                                                scenario: str,
                                                                seed: int) -> None:
    """With the simulator's default noise, the grasped point follows the hand as the
    headset tracked it (its drift included) within the targets; against the truth, the
    drift alone (the floor) is reported, and the robot is not farther from the truth
    than the floor plus its own error."""
    out = simulate(SimulateConfig(scenario=scenario, duration_s=16.0, seed_rng=seed),
                   tmp_path / scenario)
    gt = load_ground_truth(out)
    assert gt is not None
    fid = guide_session(out, GuideConfig(), base2world=gt.robot_base2world).summary[
        "fidelity"]
    assert fid["engaged_frames"] > 50
    assert fid["tracked"]["median_m"] <= 0.005, fid
    assert fid["tracked"]["p95_m"] <= 0.015, fid
    assert fid["median_m"] <= fid["drift_floor"]["median_m"] + fid["tracked"]["median_m"], fid
