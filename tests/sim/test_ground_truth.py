"""Simulated sessions against their own ground truth, checked by independent means."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.robot import RobotModel
from hgcli.robot.meshes import posed_meshes
from hgcli.session.artifacts import GroundTruth, load_ground_truth
from hgcli.session.model import INDEX_TIP, LEFT, PALM, RIGHT, THUMB_TIP, Session
from hgcli.session.store import load_session


def _load(path: Path) -> tuple[Session, GroundTruth]:
    gt = load_ground_truth(path)
    assert gt is not None
    return load_session(path), gt


def _in(t: np.ndarray, a: int, b: int) -> np.ndarray:
    out: np.ndarray = (t >= a) & (t < b)
    return out


def test_scripted_dropouts_appear_where_the_script_says(dropouts: Path) -> None:
    s, gt = _load(dropouts)
    t = s.hands.t_ns
    tracked = s.hands.tracked
    # The dropouts scenario scripts the right hand out at 3.5 s (0.1 s), 7.5 s (0.5 s) and
    # 11.5 s (1.0 s); the ground truth lists them (merged with random ones).
    for start, length in ((3.5, 0.1), (7.5, 0.5), (11.5, 1.0)):
        a, b = round(start * 1e9), round((start + length) * 1e9)
        assert not tracked[_in(t, a, b), RIGHT].any()
        assert any(d.hand == RIGHT and d.start_ns <= a and d.end_ns >= b for d in gt.dropouts)
    # Frames outside every listed dropout are tracked; inside, not; the left hand of a
    # one-hand scenario is never tracked.
    out = np.zeros(len(t), bool)
    for d in gt.dropouts:
        assert d.hand == RIGHT
        out |= _in(t, d.start_ns, d.end_ns)
    assert np.array_equal(tracked[:, RIGHT], ~out)
    assert not tracked[:, LEFT].any()
    assert np.isnan(s.hands.position[~tracked[:, RIGHT], RIGHT]).all()
    assert (s.hands.flags[~tracked[:, RIGHT], RIGHT] == 0).all()


def test_scripted_glitches_jump(dropouts: Path) -> None:
    s, gt = _load(dropouts)
    palm = s.hands.position[:, RIGHT, PALM].astype(float)
    step = np.linalg.norm(np.diff(palm, axis=0), axis=1)
    near_glitch = np.zeros(len(step), bool)
    assert len(gt.parameters["glitches"]) >= 2
    for g in gt.parameters["glitches"]:
        i = int(np.searchsorted(s.hands.t_ns, g["t_ns"]))
        near_glitch[max(i - 1, 0):i + 1] = True
        if np.isfinite(palm[i]).all() and np.isfinite(palm[i - 1]).all():
            assert step[i - 1] > 0.5 * np.linalg.norm(g["offset_m"])
    # Elsewhere a hand moves at most a few cm per frame (a brisk reach at 30 Hz).
    ok = np.isfinite(step) & ~near_glitch
    assert step[ok].max() < 0.05


def _distance_to_link(robot: RobotModel, gt: GroundTruth, frame: int, link: str,
                      point: np.ndarray) -> float:
    import trimesh

    mesh = posed_meshes(robot, gt.joint_positions[frame], gt.robot_base2world,  # type: ignore[index]
                        "visual")[link]
    return float(trimesh.proximity.closest_point(mesh, point[None])[1][0])


@pytest.mark.parametrize("fixture", ["push_a1", "drag", "two_hands"])
def test_control_point_is_near_the_link_during_contact(request: pytest.FixtureRequest,
                                                       kr5: RobotModel, fixture: str) -> None:
    path: Path = request.getfixturevalue(fixture)
    s, gt = _load(path)
    truth = np.load(path / gt.parameters["control_truth_file"])
    assert gt.contacts
    for c in gt.contacts:
        frames = np.flatnonzero((s.hands.t_ns >= c.start_ns) & (s.hands.t_ns <= c.end_ns))
        for i in frames[:: max(1, len(frames) // 6)]:
            # The true control point is on the grasped link (grasp offset 2 cm) ...
            d_true = _distance_to_link(kr5, gt, i, c.link, truth[i, c.hand])
            assert d_true < 0.03
            # ... and the recorded hand, with noise and latency, still within a zone's reach.
            joints = s.hands.position[i, c.hand].astype(float)
            kind = gt.parameters["control_point"]
            rec = {"palm": joints[PALM], "index_tip": joints[INDEX_TIP],
                   "pinch": 0.5 * (joints[THUMB_TIP] + joints[INDEX_TIP])}[kind]
            if np.isfinite(rec).all():
                assert _distance_to_link(kr5, gt, i, c.link, rec) < 0.08
        outside = ~((s.hands.t_ns >= c.start_ns) & (s.hands.t_ns <= c.end_ns))
        others = [o for o in gt.contacts if o.hand == c.hand]
        for o in others:
            outside &= ~((s.hands.t_ns >= o.start_ns) & (s.hands.t_ns <= o.end_ns))
        assert np.isnan(truth[outside, c.hand]).all()


def test_target_path_rides_on_the_link(kr5: RobotModel, push_a1: Path) -> None:
    _s, gt = _load(push_a1)
    assert gt.target_path is not None and gt.target_t_ns is not None
    first = gt.parameters["gestures"][0]
    point = np.asarray(first["control_point_in_link"])
    frames = np.searchsorted(gt.joint_t_ns, gt.target_t_ns)  # type: ignore[arg-type]
    q = gt.joint_positions[frames]  # type: ignore[index]
    pose = gt.robot_base2world @ kr5.link_pose(q, gt.target_link)
    fk = pose[:, :3, :3] @ point + pose[:, :3, 3]
    first_contact = gt.target_t_ns <= gt.contacts[0].end_ns
    assert np.allclose(fk[first_contact], gt.target_path[first_contact], atol=1e-5)
    # A1 turns the grasped point about the base's vertical axis by 20°.
    rel = gt.target_path[first_contact] - gt.robot_base2world[:3, 3]
    ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    assert abs(ang[-1] - ang[0]) == pytest.approx(20.0, abs=0.1)


def test_push_a1_moves_only_a1_by_the_script(push_a1: Path) -> None:
    s, gt = _load(push_a1)
    q = np.degrees(gt.joint_positions)  # type: ignore[arg-type]
    assert np.allclose(q[:, 1:], q[0, 1:])
    assert np.allclose(q[0], np.degrees(s.manifest.joints_at_seed))
    t = gt.joint_t_ns / 1e9  # type: ignore[operator]
    assert q[np.searchsorted(t, 7.0), 0] - q[0, 0] == pytest.approx(20.0)
    assert q[-1, 0] == pytest.approx(q[0, 0])
    # The robot is still whenever no hand is in contact.
    moving = np.abs(np.gradient(q[:, 0])) > 1e-9
    in_contact = np.zeros(len(t), bool)
    for c in gt.contacts:
        in_contact |= (gt.joint_t_ns >= c.start_ns) & (gt.joint_t_ns <= c.end_ns)  # type: ignore[operator]
    assert not (moving & ~in_contact).any()


def test_drag_follows_the_scripted_path(kr5: RobotModel, drag: Path) -> None:
    _s, gt = _load(drag)
    assert gt.target_path is not None and gt.target_t_ns is not None
    first = gt.target_t_ns <= gt.contacts[0].end_ns
    path = gt.target_path[first]
    # Scripted: +15 cm x, +15 cm y, -10 cm z in world (base yaw 0).
    assert np.allclose(path[-1] - path[0], [0.15, 0.15, -0.1], atol=2e-3)
    q = gt.joint_positions
    assert kr5.within_limits(q).all()  # type: ignore[arg-type]
    r = (gt.robot_base2world @ kr5.link_pose(q, "link_6"))[:, :3, :3]
    tilt = np.degrees(np.arccos(np.clip((np.trace(r[0].T @ r, axis1=1, axis2=2) - 1) / 2,
                                        -1, 1)))
    assert tilt.max() < 3.0


def test_pinch_brings_thumb_and_index_together_only_in_contact(two_hands: Path) -> None:
    s, gt = _load(two_hands)
    t = s.hands.t_ns
    for c in gt.contacts:
        mid = (c.start_ns + c.end_ns) // 2
        i = int(np.searchsorted(t, mid))
        tips = s.hands.position[i, c.hand, [THUMB_TIP, INDEX_TIP]].astype(float)
        if np.isfinite(tips).all():
            assert np.linalg.norm(tips[0] - tips[1]) < 0.015
    i0 = 5  # at rest, before any reach
    tips = s.hands.position[i0, RIGHT, [THUMB_TIP, INDEX_TIP]].astype(float)
    assert np.linalg.norm(tips[0] - tips[1]) > 0.05
    assert s.manifest.hand_rate_hz == 60.0
    assert np.allclose(np.diff(t), 1e9 / 60, atol=1)


def test_hand_skeleton_noise_matches_the_configured_jitter(push_a1: Path) -> None:
    s, _gt = _load(push_a1)
    pos = s.hands.position[:, RIGHT].astype(float)
    ok = np.isfinite(pos[:, 0]).all(axis=1) & np.isfinite(pos[:, 1]).all(axis=1)
    # Palm to wrist is a rigid 7 cm; its spread comes from the per-joint jitter alone
    # (the slow error moves the whole hand): along the bone std = jitter * sqrt(2).
    bone = np.linalg.norm(pos[ok, 0] - pos[ok, 1], axis=1)
    assert np.mean(bone) == pytest.approx(0.070, abs=0.001)
    assert np.std(bone) == pytest.approx(0.002 * np.sqrt(2), rel=0.2)
    q = s.hands.orientation[:, RIGHT].astype(float)
    valid = np.isfinite(q).all(axis=-1)
    assert valid.sum() > 0.9 * len(q) * 26
    assert np.allclose(np.linalg.norm(q[valid], axis=-1), 1.0, atol=1e-5)


def test_joint_frames_follow_openxr(push_a1: Path) -> None:
    from hgcli.frames import quat_xyzw_to_matrix

    s, _ = _load(push_a1)
    i = 3
    pos = s.hands.position[i, RIGHT].astype(float)
    rot = quat_xyzw_to_matrix(s.hands.orientation[i, RIGHT].astype(float))
    # -z of index proximal points along the bone to index intermediate (noise aside).
    bone = pos[8] - pos[7]
    bone /= np.linalg.norm(bone)
    assert -rot[7][:, 2] @ bone > 0.9


def test_seed_joints_and_manifest_agree_with_truth(push_a1: Path) -> None:
    s, gt = _load(push_a1)
    assert np.allclose(gt.parameters["seed_base2world"], s.manifest.seed_base2world, atol=1e-6)
    assert not np.allclose(gt.robot_base2world, s.manifest.seed_base2world)
    assert s.manifest.created_by.startswith("hgcli simulate ")
    assert tuple(gt.parameters["joints_at_seed"]) == pytest.approx(s.manifest.joints_at_seed)


def test_tracking_is_lost_more_often_on_dark_surfaces(tmp_path: Path) -> None:
    from hgcli.sim import SimulateConfig, simulate

    # One long hold on the dark flange link (link_6) and as long idle: dropouts start
    # near_robot_factor × dark_surface_factor = 9 times more often while holding.
    script = tmp_path / "hold.toml"
    script.write_text("duration_s = 240.0\n[[gesture]]\nkind = 'hold'\nhand = 'right'\n"
                      "start_s = 1.0\nlink = 'link_6'\nmove_s = 115.0\n")
    out = simulate(SimulateConfig(script=str(script), dropout_rate_per_min=6.0,
                                  long_dropout_rate_per_min=0.0, glitch_rate_per_min=0.0,
                                  seed_rng=8), tmp_path / "dark")
    gt = load_ground_truth(out)
    assert gt is not None
    c = gt.contacts[0]
    assert c.link == "link_6" and "link_6" in gt.parameters["dark_links"]
    near = [d for d in gt.dropouts if c.start_ns - 300_000_000 <= d.start_ns
            <= c.end_ns + 300_000_000]
    far = [d for d in gt.dropouts if d not in near]
    span_near = (c.end_ns - c.start_ns) / 60e9 + 0.01
    span_far = 240.0 / 60.0 - span_near
    rate_near, rate_far = len(near) / span_near, len(far) / span_far
    assert rate_far == pytest.approx(6.0, rel=0.6)
    assert rate_near > 4.0 * rate_far
