"""Zones against trimesh's own point-in-mesh test; the One Euro filter against its paper."""

from __future__ import annotations

import numpy as np

from hgcli.guidance.filters import dead_band_step, one_euro
from hgcli.guidance.zones import build_zones
from hgcli.robot.meshes import link_mesh
from hgcli.robot.model import RobotModel


def test_zone_without_margin_is_the_hull_trimesh_agrees(kr5: RobotModel) -> None:
    zones = build_zones(kr5, 0.0)
    q = np.radians([20.0, -70.0, 60.0, 10.0, 40.0, 0.0])
    seg = kr5.segment_frames(q)
    rng = np.random.default_rng(0)
    for k, name in enumerate(zones.link_names):
        hull = link_mesh(kr5, name).convex_hull
        pose = kr5.link_pose(q, name)
        lo, hi = hull.bounds
        local = rng.uniform(lo - 0.05, hi + 0.05, (1500, 3))
        truth = hull.contains(local)
        base = local @ pose[:3, :3].T + pose[:3, 3]
        # this zone alone (contains() lets distal zones overwrite proximal ones)
        rows = slice(zones.start[k], zones.start[k + 1])
        f = seg[zones.segment[k]]
        loc_s = (base - f[:3, 3]) @ f[:3, :3]
        got = np.all(loc_s @ zones.normals[rows].T <= zones.offsets[rows] + 1e-9, axis=1)
        agree = np.mean(got == truth)
        assert agree > 0.999, (name, agree)


def test_margin_inflates_by_at_least_the_margin(kr5: RobotModel) -> None:
    zones = build_zones(kr5, 0.04)
    q = np.zeros(6)
    seg = kr5.segment_frames(q)
    hull = link_mesh(kr5, "link_2").convex_hull
    pose = kr5.link_pose(q, "link_2")
    # points 3.9 cm outside the hull along face normals are in; 8 cm outside are out
    centres = hull.triangles_center[:200]
    normals = hull.face_normals[:200]
    k = zones.link_names.index("link_2")
    for dist, expect in ((0.039, True), (0.08, False)):
        local = centres + dist * normals
        base = local @ pose[:3, :3].T + pose[:3, 3]
        f = seg[zones.segment[k]]
        rows = slice(zones.start[k], zones.start[k + 1])
        loc_s = (base - f[:3, 3]) @ f[:3, :3]
        inside = np.all(loc_s @ zones.normals[rows].T <= zones.offsets[rows] + zones.margin,
                        axis=1)
        assert np.all(inside == expect)


def test_most_distal_zone_wins_at_the_elbow(kr5: RobotModel) -> None:
    zones = build_zones(kr5, 0.04)
    q = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    elbow = kr5.joint_frames(q)[2, :3, 3]   # on the A3 axis: in link_2's and link_3's zones
    got = zones.contains(kr5.segment_frames(q), elbow[None])[0]
    assert zones.link_names[got] == "link_3"


def _amplitude(signal: np.ndarray, t: np.ndarray, hz: float) -> float:
    c = np.exp(-2j * np.pi * hz * t)
    return float(2 * abs(np.mean(signal * c)))


def test_one_euro_is_a_first_order_lowpass_at_min_cutoff_when_beta_is_zero() -> None:
    # beta = 0: the filter is the exponential smoother alpha = 1 / (1 + tau / Te), i.e. a
    # first-order low-pass: -3 dB (1/sqrt 2) at min_cutoff, 1/sqrt(1 + 100) at 10 times it.
    rate, fc = 1000.0, 2.0
    t = np.arange(0, 20, 1 / rate)
    for hz, expect in ((fc, 1 / np.sqrt(2)), (10 * fc, 1 / np.sqrt(101))):
        x = np.zeros((len(t), 3))
        x[:, 0] = np.sin(2 * np.pi * hz * t)
        y = one_euro(t, x, fc, 0.0, 1.0)
        steady = t > 5
        amp = _amplitude(y[steady, 0], t[steady], hz)
        assert abs(amp - expect) / expect < 0.03, (hz, amp, expect)


def test_one_euro_speed_raises_the_cutoff_and_cuts_lag() -> None:
    # On a ramp at speed v the steady lag of a first-order filter is v / (2 pi fc) with
    # fc = min_cutoff + beta * v (the paper's adaptive cutoff).
    rate, v = 500.0, 0.2
    t = np.arange(0, 5, 1 / rate)
    x = np.zeros((len(t), 3))
    x[:, 1] = v * t
    for beta in (0.0, 40.0):
        y = one_euro(t, x, 1.0, beta, 1.0)
        lag = x[-1, 1] - y[-1, 1]
        fc = 1.0 + beta * v
        assert abs(lag - v / (2 * np.pi * fc)) < 0.05 * v / (2 * np.pi * fc) + 1e-4, beta


def test_dead_band_holds_tremor_and_passes_motion() -> None:
    anchor = np.zeros(3)
    rng = np.random.default_rng(1)
    for _ in range(500):
        dead_band_step(anchor, rng.uniform(-0.0007, 0.0007, 3) / np.sqrt(3), 0.001)
    np.testing.assert_array_equal(anchor, np.zeros(3))
    dead_band_step(anchor, np.array([0.05, 0.0, 0.0]), 0.001)
    np.testing.assert_allclose(anchor, [0.049, 0.0, 0.0])
