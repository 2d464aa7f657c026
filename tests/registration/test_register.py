"""Seeded and global registration against known base poses; the quality verdict."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.frames import xyz_yaw_to_transform
from hgcli.registration import RegisterConfig, register_scan
from hgcli.registration.pipeline import prepare
from hgcli.registration.prepared import Timer
from hgcli.registration.quality import assess
from hgcli.registration.seeded import yaw_about

SMALL = {"samples": 60_000}


def _seed(truth: np.ndarray, dist: float, deg: float, angle: float) -> np.ndarray:
    seed = yaw_about(truth, deg)
    seed[:2, 3] += dist * np.array([np.cos(angle), np.sin(angle)])
    return seed


@pytest.mark.parametrize(("dist", "deg", "angle"), [(0.05, 10.0, 0.3), (0.15, -30.0, 2.0),
                                                    (0.30, 60.0, 4.0), (0.30, -60.0, 1.0)])
def test_seeded_finds_the_true_pose_from_a_rough_seed(kr5, cell, dist, deg, angle) -> None:
    cfg = RegisterConfig(method="seeded", **SMALL)
    reg = register_scan(cell.mesh, kr5, cell.joints, _seed(cell.base2world, dist, deg, angle),
                        cfg, true_base2world=cell.base2world)
    assert reg.success, reg.verdict
    assert reg.ground_truth_error["translation_m"] < 0.004
    assert reg.ground_truth_error["rotation_deg"] < 0.3
    assert reg.metrics["fitness"] > 0.8


def test_global_needs_no_seed_with_a_table_2_cm_away(kr5) -> None:
    from tests.registration.scenes import make_cell

    near = make_cell(kr5, seed=5, table_gap=0.02, edge=0.05)
    reg = register_scan(near.mesh, kr5, near.joints, None, RegisterConfig(method="global",
                                                                          **SMALL),
                        true_base2world=near.base2world)
    assert reg.method == "global"
    assert reg.success, reg.verdict
    assert reg.ground_truth_error["translation_m"] < 0.004
    assert reg.ground_truth_error["rotation_deg"] < 0.3


def test_auto_falls_back_to_global_when_the_seed_is_wrong_way_round(kr5, cell) -> None:
    seed = _seed(cell.base2world, 0.2, 170.0, 0.0)
    reg = register_scan(cell.mesh, kr5, cell.joints, seed, RegisterConfig(**SMALL),
                        true_base2world=cell.base2world)
    assert reg.success, reg.verdict
    assert reg.ground_truth_error["translation_m"] < 0.004


def test_bias_check_flags_a_10_mm_offset_that_rms_and_fitness_miss(kr5, cell) -> None:
    cfg = RegisterConfig(**SMALL)
    prep = prepare(cell.mesh, kr5, cell.joints, cell.base2world, cfg, Timer())
    good = assess(prep.scene, prep.model, cell.base2world, kr5.link_names, cfg,
                  spacing=prep.spacing)
    off = cell.base2world.copy()
    off[:3, 3] += [0.007, -0.007, 0.0]  # 9.9 mm sideways
    bad = assess(prep.scene, prep.model, off, kr5.link_names, cfg, spacing=prep.spacing)
    assert good.verdict["ok"] and not bad.verdict["ok"]
    # the paper's metric and fitness barely move ...
    assert bad.metrics["fitness"] > good.metrics["fitness"] - 0.1
    assert bad.metrics["rms_m"] < good.metrics["rms_m"] + 0.004
    # ... the bias estimate sees about the offset, and the confidence drops below 0.5,
    # the bias factor's value at its gate (max_bias_m)
    assert 0.006 < bad.metrics["bias_m"] < 0.014
    assert bad.verdict["confidence"] < 0.5 < good.verdict["confidence"]
    assert any("bias" in r for r in bad.verdict["reasons"])


@pytest.mark.parametrize("density", ["small", "big"])
def test_the_settled_bias_sees_a_turn_of_a_degree_that_one_step_does_not(kr5, cell,
                                                                        density) -> None:
    # a 1.2 deg turn about the base moves the far links by 2-3 cm, past the step's 2 cm
    # gate: one step sees a fraction of it; steps matched again after each see it whole
    cfg = RegisterConfig(density=density)
    prep = prepare(cell.mesh, kr5, cell.joints, cell.base2world, cfg, Timer())
    truth = assess(prep.scene, prep.model, cell.base2world, kr5.link_names, cfg,
                   spacing=prep.spacing)
    turned = assess(prep.scene, prep.model, yaw_about(cell.base2world, 1.2), kr5.link_names,
                    cfg, spacing=prep.spacing)
    assert truth.metrics["bias_deg"] < 0.3 and truth.metrics["bias_m"] < 0.003
    assert 0.9 < turned.metrics["bias_deg"] < 1.5
    assert turned.metrics["bias_step_deg"] < turned.metrics["bias_deg"] - 0.2
    assert truth.verdict["ok"] and not turned.verdict["ok"]


@pytest.mark.parametrize("method", ["global", "seeded"])
def test_a_rotationally_symmetric_robot_cannot_be_decided(tmp_path, method) -> None:
    from hgcli.robot import load_robot
    from hgcli.robot.meshes import robot_mesh
    from hgcli.session.model import SpatialMesh

    urdf = tmp_path / "post.urdf"
    urdf.write_text("""<robot name="post">
      <link name="base_link"><visual><origin xyz="0 0 0.4"/><geometry>
        <cylinder radius="0.15" length="0.8"/></geometry></visual></link>
      <link name="top"><visual><origin xyz="0 0 0.1"/><geometry>
        <cylinder radius="0.08" length="0.2"/></geometry></visual></link>
      <joint name="j1" type="revolute"><parent link="base_link"/><child link="top"/>
        <origin xyz="0 0 0.8"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>""")
    robot = load_robot(urdf)
    import trimesh

    truth = xyz_yaw_to_transform(0.5, 0.2, 0.0, 0.4)
    floor = trimesh.creation.box(extents=(3, 3, 0.02))
    floor.apply_translation((0.5, 0.2, -0.01))
    scene = trimesh.util.concatenate([floor, robot_mesh(robot, [0.0], truth, kind="visual")])
    v, f = trimesh.remesh.subdivide_to_size(scene.vertices, scene.faces, max_edge=0.05)
    mesh = SpatialMesh(np.asarray(v), np.asarray(f, np.int64))
    seed = None if method == "global" else truth
    reg = register_scan(mesh, robot, [0.0], seed, RegisterConfig(method=method, **SMALL))
    assert not reg.success
    assert reg.metrics["ambiguity"] >= 0.95
    assert any("ambiguous" in r for r in reg.verdict["reasons"])


def test_a_refused_pose_with_a_deviating_model_says_a_closer_model_may_register() -> None:
    from hgcli.registration.quality import judge

    cfg = RegisterConfig()
    # a right-looking fit whose worst link moves the pose by 0.6 of the mismatch limit
    # (over half of it, under the limit itself), its links 10 mm apart
    fits = {"fitness": 0.8, "tight_fitness": 0.5, "coverage": 0.8, "visible_fitness": 0.9,
            "visible_tight_fitness": 0.6, "rms_m": 0.006, "bias_m": 0.001,
            "bias_deg": 0.1, "link_spread_m": 0.01, "worst_link_visible_fitness": 0.8,
            "link_jackknife_m": 0.6 * cfg.mismatch_jackknife_m, "link_jackknife_deg": 0.3,
            "ambiguity": 0.0}
    accepted = judge(fits, cfg)
    assert accepted["ok"] and not accepted["model_mismatch"]
    assert any("deviates from the scanned robot by about 10 mm" in w
               and "--robot URDF -p DIR" in w for w in accepted["warnings"])
    # the same model, but the data still pull the pose a degree round: refused, and the
    # refusal names the model as a way out
    refused = judge(fits | {"bias_deg": 1.0}, cfg)
    assert not refused["ok"] and not refused["model_mismatch"]
    assert "rotation bias" in refused["reasons"][0]
    assert any("deviates" in r and "kuka_kr5_support" in r for r in refused["reasons"][1:])
