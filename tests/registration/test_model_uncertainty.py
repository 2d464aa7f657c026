"""The pose uncertainty a deviating robot model causes, against the simulator's ground truth.

A model whose surfaces sit off the robot's holds the fit's optimum off the true pose; the
verdict estimates how far (``quality.model_uncertainty``) and refuses a pose when the
settled bias and that estimate together can reach a centimetre."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hgcli.registration import RegisterConfig, register_scan
from hgcli.registration.pipeline import prepare
from hgcli.registration.prepared import Timer
from hgcli.registration.quality import assess, ground_truth_error, judge, model_uncertainty
from hgcli.sim import SimulateConfig, make_scan

#: the estimate's own parts: without them the verdict is the settled bias's alone
UNCERTAINTY_KEYS = ("link_jackknife_se_m", "link_jackknife_se_deg", "inflation_shift_m",
                    "inflation_shift_deg")


@pytest.fixture(scope="module")
def scan(kr5: Any) -> Any:
    # a 2 cm re-meshing grid and 60,000 samples: between the paper's presets, and fast
    cfg = SimulateConfig(density="custom", voxel_m=0.02, samples=60_000, table_distance_m=0.03,
                         seed_error=(0.30, 60.0), seed_rng=5, tool=False, cables=False,
                         joints_deg=(30.0, -70.0, 100.0, 20.0, -40.0, 0.0))
    return make_scan(cfg, robot=kr5)


@pytest.fixture(scope="module")
def models(kr5: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from hgcli.sim.perturb import perturbed_robot

    tmp = tmp_path_factory.mktemp("models")
    return {"scale 0.05": perturbed_robot(kr5, "scale", 0.05, tmp, seed=5),
            "offset 0.02": perturbed_robot(kr5, "offset", 0.02, tmp, seed=5)}


def _fit(scan: Any, robot: Any) -> Any:
    """Registered from the true pose: where the data hold a pose with this model."""
    cfg = RegisterConfig(method="seeded", samples=scan.samples)
    return register_scan(scan.mesh, robot, scan.joints, scan.robot_base2world, cfg,
                         true_base2world=scan.robot_base2world)


@pytest.mark.parametrize("name", ["matching", "scale 0.05", "offset 0.02"])
def test_the_estimate_is_about_how_far_the_models_optimum_lies_from_the_truth(
        kr5, scan, models, name) -> None:
    """Every link's mesh 5 % too big (p90 12 mm), or every moving link 2 cm off (p90
    17 mm): the optimum lies millimetres off the truth, and the estimate says about as
    much; the matching model's lies within a millimetre, and so does its estimate."""
    robot = kr5 if name == "matching" else models[name].robot
    reg = _fit(scan, robot)
    off = reg.ground_truth_error["translation_m"]
    unc_m, unc_deg = model_uncertainty(reg.metrics)
    if name == "matching":
        assert off < 0.001 and unc_m < 0.0015 and unc_deg < 0.2
    else:
        assert off > 0.004  # the model really holds the pose off the truth
        assert 0.5 * off <= unc_m <= 2.0 * off


def test_a_pose_a_centimetre_off_beyond_the_models_own_fit_is_refused(scan, models) -> None:
    """The pose 10.5 mm from the truth, on the far side of a 5 %-scaled model's fit: the
    data pull it back only to that fit, a few millimetres, so the bias alone would call it
    good; with the model's uncertainty added the verdict refuses it and says why."""
    robot = models["scale 0.05"].robot
    fit = _fit(scan, robot).robot_base2world
    truth = scan.robot_base2world
    away = fit[:3, 3] - truth[:3, 3]
    pose = fit.copy()
    pose[:3, 3] = truth[:3, 3] + 0.0105 * away / np.linalg.norm(away)
    assert ground_truth_error(pose, truth)["translation_m"] >= 0.010  # a wrong pose
    cfg = RegisterConfig(samples=scan.samples)
    prep = prepare(scan.mesh, robot, scan.joints, pose, cfg, Timer())
    q = assess(prep.scene, prep.model, pose, robot.link_names, cfg, spacing=prep.spacing)
    bias_alone = judge({k: v for k, v in q.metrics.items() if k not in UNCERTAINTY_KEYS}, cfg)
    assert bias_alone["ok"]
    assert not q.verdict["ok"]
    assert any("the model's uncertainty" in r for r in q.verdict["reasons"])
