"""Online scaling: the pinch gesture of the free hand and the schedule, recorded per command."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.config import section_from_mapping
from hgcli.errors import ConfigError
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.scaling import GainSchedule, ScalingConfig, gesture_gain
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_trajectory

from .beyond_sessions import HOME, times, tool_push, track, write

KR5 = load_robot("kr5_arc")


def _frames(aperture: np.ndarray, tracked: np.ndarray | None = None):  # type: ignore[no-untyped-def]
    n = len(aperture)
    left = np.tile([0.5, 0.5, 1.0], (n, 1)).astype(float)
    if tracked is not None:
        left[~tracked] = np.nan
    hands = track(times(n), None, left, aperture)
    return hands.t_ns, hands.position, hands.flags


def test_gesture_map_endpoints_and_log_midpoint() -> None:
    cfg = ScalingConfig(gesture=True)
    g = gesture_gain(np.array([0.0, 0.015, 0.12, 0.5, (0.015 + 0.12) / 2]), cfg)
    assert g[:4] == pytest.approx([0.2, 0.2, 2.0, 2.0])
    assert g[4] == pytest.approx(math.sqrt(0.2 * 2.0))  # log-linear: geometric mean


def test_gesture_is_smoothed_with_the_time_constant() -> None:
    cfg = ScalingConfig(gesture=True, smoothing_s=0.2, hysteresis=0.0)
    ap = np.r_[np.full(60, 0.12), np.full(120, 0.015)]  # 2x, then fingers together
    t, pos, flags = _frames(ap)
    gains = GainSchedule(cfg, 1.0)(t, pos, flags)
    assert gains[59] == pytest.approx(2.0)
    # After one time constant the log gain has covered 1 - 1/e of the way to 0.2.
    k = 59 + 12  # 0.2 s (12 frames at 60 Hz) after the last 2x frame
    expected = math.exp(math.log(2.0) + (1 - math.exp(-1)) * (math.log(0.2) - math.log(2.0)))
    assert gains[k] == pytest.approx(expected, rel=0.03)
    assert gains[-1] == pytest.approx(0.2, rel=1e-3)


def test_hysteresis_ignores_finger_tremor_and_untracked_hand_holds() -> None:
    cfg = ScalingConfig(gesture=True, smoothing_s=0.05, hysteresis=0.05)
    rng = np.random.default_rng(0)
    ap = 0.06 + rng.uniform(-0.001, 0.001, 240)  # ±1 mm tremor around 6 cm
    tracked = np.ones(240, bool)
    tracked[120:180] = False
    ap[180:] = 0.10  # back in view with a wider pinch
    t, pos, flags = _frames(ap, tracked)
    gains = GainSchedule(cfg, 1.0)(t, pos, flags)
    steady = gains[30:120]
    assert np.ptp(steady) == 0.0  # no flicker
    assert steady[0] == pytest.approx(gesture_gain(np.array([0.06]), cfg)[0], rel=0.06)
    assert np.all(gains[120:180] == gains[119])  # held while out of view
    assert gains[-1] == pytest.approx(gesture_gain(np.array([0.10]), cfg)[0], rel=0.06)


def test_stateful_frame_by_frame_equals_one_block() -> None:
    cfg = ScalingConfig(gesture=True, schedule=((0.5, 0.5), (1.0, 1.5)))
    rng = np.random.default_rng(1)
    ap = np.clip(0.06 + np.cumsum(rng.normal(0, 0.003, 120)), 0.0, 0.2)
    t, pos, flags = _frames(ap)
    block = GainSchedule(cfg, 1.0)(t, pos, flags)
    one = GainSchedule(cfg, 1.0)
    single = np.concatenate([one(t[i:i + 1], pos[i:i + 1], flags[i:i + 1])
                             for i in range(len(t))])
    assert np.array_equal(block, single)


def test_schedule_steps_at_its_times() -> None:
    cfg = ScalingConfig(schedule=((1.0, 0.2), (2.0, 2.0)))
    sched = GainSchedule(cfg, 1.0, t0_ns=0)
    t = np.array([0, 999_999_999, 1_000_000_000, 1_500_000_000, 2_000_000_000, 9e9], np.int64)
    assert list(sched.schedule_gain(t)) == [1.0, 1.0, 0.2, 0.2, 2.0, 2.0]


@pytest.mark.parametrize("bad", [{"schedule": [[1.0, 0.5], [0.5, 1.0]]},
                                 {"schedule": [[0.0, 11.0]]},
                                 {"pinch_min_m": 0.2}, {"gain_min": 0.0}])
def test_bad_scaling_config_is_rejected(bad: dict) -> None:  # type: ignore[type-arg]
    with pytest.raises(ConfigError, match="scaling"):
        section_from_mapping(GuideConfig, {"scaling": bad}, "guide").validate()


def _moves(traj, t0: float, t1: float) -> float:  # type: ignore[no-untyped-def]
    tt = traj.t_ns * 1e-9
    sel = (tt >= t0) & (tt <= t1)
    pts = KR5.fk(traj.position[sel])[:, :3, 3]
    return float(np.linalg.norm(pts[-1] - pts[0]))


def test_schedule_is_recorded_per_command_and_scales_the_drag(tmp_path: Path) -> None:
    t, right = tool_push(KR5, 4.0, [0.0, 0.05, 0.0])
    session = write(tmp_path / "s", KR5, track(t, right), HOME)
    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text('[guide]\nmode = "ee"\n[guide.scaling]\n'
                        'schedule = [[0.0, 1.0], [2.0, 0.2]]\n')
    res = CliRunner().invoke(app, ["guide", str(session), "--config", str(cfg_file)])
    assert res.exit_code == 0, res.output
    traj = load_trajectory(session)
    tt = traj.t_ns * 1e-9
    assert np.all(traj.gain[tt < 2.0 - 1e-3] == 1.0)
    assert np.all(traj.gain[(tt > 2.0 + 0.02) & (tt < 4.0)] == 0.2)
    # The same hand speed moves the tool a fifth as far under 0.2x (ruckig's lag aside).
    fast, slow = _moves(traj, 1.2, 1.9), _moves(traj, 2.8, 3.5)
    assert slow / fast == pytest.approx(0.2, abs=0.04)


def test_gesture_gain_is_recorded_in_the_trajectory(tmp_path: Path) -> None:
    t, right = tool_push(KR5, 3.0, [0.0, 0.05, 0.0])
    n = len(t)
    left = np.tile([0.3, 0.8, 1.2], (n, 1)).astype(float)
    ap = np.where(t * 1e-9 < 1.5, 0.12, 0.015)  # 2x, then 0.2x
    session = write(tmp_path / "s", KR5, track(t, right, left, ap), HOME)
    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text('[guide]\nmode = "ee"\n[guide.scaling]\ngesture = true\n')
    res = CliRunner().invoke(app, ["guide", str(session), "--config", str(cfg_file)])
    assert res.exit_code == 0, res.output
    traj = load_trajectory(session)
    tt = traj.t_ns * 1e-9
    assert np.all(traj.gain[(tt > 0.2) & (tt < 1.5)] == pytest.approx(2.0))
    assert np.all(traj.gain[(tt > 2.5) & (tt < 3.0)] == pytest.approx(0.2, rel=0.06))
