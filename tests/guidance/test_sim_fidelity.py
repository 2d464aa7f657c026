"""Fidelity on the simulator's push scenarios: the grasped point follows the hand.

The simulator's tracking noise (a slow 8 mm drift and 2 mm jitter by default) is real
error no guidance can remove; with it off, what is left is the algorithm's own error:
the targets are median <= 5 mm and p95 <= 15 mm (after the reported lag).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.pipeline import guide_session
from hgcli.session.artifacts import load_ground_truth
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
