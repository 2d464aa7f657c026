"""Registration against the simulator's ground truth (hgcli.sim: SDF re-meshed scans with
noise, holes, outliers, walls, clutter and a table close to the robot)."""

from __future__ import annotations

import pytest

from hgcli.registration import RegisterConfig, register_scan
from hgcli.sim import SimulateConfig, make_scan


def _scan(kr5, extras: bool):
    # a 2 cm re-meshing grid and 60,000 samples: between the paper's presets, and fast
    cfg = SimulateConfig(density="custom", voxel_m=0.02, samples=60_000, table_distance_m=0.03,
                         seed_error=(0.30, 60.0), seed_rng=5, tool=extras, cables=extras,
                         joints_deg=(30.0, -70.0, 100.0, 20.0, -40.0, 0.0))
    return make_scan(cfg, robot=kr5)


@pytest.fixture(scope="module")
def matched(kr5):
    return _scan(kr5, extras=False)


@pytest.fixture(scope="module")
def mismatched(kr5):
    return _scan(kr5, extras=True)


def _check(reg, t_max: float, r_max: float) -> None:
    assert reg.success, reg.verdict
    assert reg.ground_truth_error["translation_m"] <= t_max
    assert reg.ground_truth_error["rotation_deg"] <= r_max


def test_seeded_from_a_30cm_60deg_seed_with_a_table_3cm_away(kr5, matched) -> None:
    reg = register_scan(matched.mesh, kr5, matched.joints, matched.seed_base2world,
                        RegisterConfig(method="seeded", samples=matched.samples),
                        true_base2world=matched.robot_base2world)
    _check(reg, 0.004, 0.3)


def test_global_without_any_seed(kr5, matched) -> None:
    reg = register_scan(matched.mesh, kr5, matched.joints, None,
                        RegisterConfig(method="global", samples=matched.samples),
                        true_base2world=matched.robot_base2world)
    _check(reg, 0.004, 0.3)


def test_a_torch_and_cables_the_model_lacks(kr5, mismatched) -> None:
    reg = register_scan(mismatched.mesh, kr5, mismatched.joints, mismatched.seed_base2world,
                        RegisterConfig(samples=mismatched.samples),
                        true_base2world=mismatched.robot_base2world)
    _check(reg, 0.010, 1.0)


def test_a_model_that_does_not_fit_the_robot_says_so(kr5, matched, tmp_path) -> None:
    """Links 4 cm off the robot's: refused, with the one line that names the model as the
    problem and what to do; the matching model gets no such line."""
    from hgcli.sim.perturb import perturbed_robot

    wrong = perturbed_robot(kr5, "offset", 0.04, tmp_path, seed=2)
    assert wrong.deviation["p90_m"] > 0.025  # the claim, checked against trimesh elsewhere
    cfg = RegisterConfig(method="seeded", samples=matched.samples)
    reg = register_scan(matched.mesh, wrong.robot, matched.joints, matched.seed_base2world,
                        cfg, true_base2world=matched.robot_base2world)
    assert not reg.success
    assert reg.verdict["model_mismatch"]
    first = reg.verdict["reasons"][0]
    assert "does not fit the scanned robot" in first
    assert "--robot URDF -p DIR" in first and "kuka_kr5_support" in first
    right = register_scan(matched.mesh, kr5, matched.joints, matched.seed_base2world, cfg,
                          true_base2world=matched.robot_base2world)
    assert right.success and not right.verdict["model_mismatch"]


def test_a_model_whose_links_sit_1cm_off_still_registers(kr5, matched, tmp_path) -> None:
    """A user's slightly-off model (every moving link 1 cm off, p90 surface deviation
    about 8 mm): the pose it finds is right and accepted, not refused as a model that
    does not fit."""
    from hgcli.sim.perturb import perturbed_robot

    near = perturbed_robot(kr5, "offset", 0.01, tmp_path, seed=6)
    assert 0.005 < near.deviation["p90_m"] < 0.012  # the claim, checked against trimesh elsewhere
    reg = register_scan(matched.mesh, near.robot, matched.joints, matched.seed_base2world,
                        RegisterConfig(method="seeded", samples=matched.samples),
                        true_base2world=matched.robot_base2world)
    _check(reg, 0.005, 0.5)
    assert not reg.verdict["model_mismatch"]
    assert not any("does not fit" in r for r in reg.verdict["reasons"])
