"""`hgcli register` end to end, and bad input through the CLI: one line, exit 1."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.registration.seeded import yaw_about
from hgcli.session.artifacts import load_registration
from hgcli.session.model import SpatialMesh
from tests.registration.scenes import make_cell, write_session

runner = CliRunner()


@pytest.fixture(scope="module")
def session(tmp_path_factory, kr5, cell):
    seed = yaw_about(cell.base2world, 25.0)
    seed[:2, 3] += [0.12, -0.08]
    return write_session(tmp_path_factory.mktemp("reg") / "s", cell.mesh, kr5, cell.joints,
                         seed, cell.base2world)


def _run(*args: str):
    return runner.invoke(app, ["register", *args])


def test_register_writes_the_registration_and_prints_json(session, cell) -> None:
    result = _run(str(session), "--samples", "60000", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["success"] is True
    assert report["ground_truth_error"]["translation_m"] < 0.004
    reg = load_registration(session)
    np.testing.assert_allclose(reg.robot_base2world[:3, 3], cell.base2world[:3, 3], atol=0.004)
    assert reg.config["samples"] == 60000  # the effective config is inside


def test_table_output_and_a_failing_gate_exit_1(session) -> None:
    ok = _run(str(session), "--density", "small")
    assert ok.exit_code == 0, ok.output
    assert "registered" in ok.stdout and "RMS" in ok.stdout
    gated = _run(str(session), "--density", "small", "--max-rms", "0.0001")
    assert gated.exit_code == 1
    assert "could not register" in gated.stderr and "Traceback" not in gated.output
    assert load_registration(session).success is False


def test_usage_errors_exit_2(session) -> None:
    assert _run(str(session), "--method", "magic").exit_code == 2
    assert _run(str(session), "--density", "huge").exit_code == 2


def _bad_session(tmp_path, kr5, mesh, seed, name):
    return write_session(tmp_path / name, mesh, kr5, np.zeros(6), seed)


def test_a_seed_far_from_anything_is_one_clear_line(tmp_path, kr5, cell) -> None:
    seed = cell.base2world.copy()
    seed[:3, 3] += [30.0, 0.0, 0.0]
    path = write_session(tmp_path / "far", cell.mesh, kr5, cell.joints, seed)
    result = _run(str(path), "--method", "seeded", "--density", "small")
    assert result.exit_code == 1
    assert "scene points within" in result.stderr and "Traceback" not in result.output
    assert len(result.stderr.strip().splitlines()) <= 2  # one line (rich may wrap)


@pytest.mark.parametrize("kind", ["no_robot", "plane"])
def test_no_robot_or_a_flat_mesh_cannot_register(tmp_path, kr5, kind) -> None:
    if kind == "no_robot":
        empty = make_cell(kr5, seed=4, with_robot=False, table_gap=0.05, edge=0.08)
        mesh = empty.mesh
        seed = empty.base2world
    else:
        v = np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], float)
        import trimesh

        v, f = trimesh.remesh.subdivide_to_size(v, np.array([[0, 1, 2], [0, 2, 3]]), 0.1)
        mesh = SpatialMesh(np.asarray(v), np.asarray(f, np.int64))
        seed = np.eye(4)
    path = write_session(tmp_path / kind, mesh, kr5, np.zeros(6), seed)
    result = _run(str(path), "--density", "small")
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert "error:" in result.stderr
    if (path / "registration.toml").exists():
        assert load_registration(path).success is False


def test_nans_in_the_mesh_are_a_clear_error(tmp_path, session) -> None:
    bad = tmp_path / "nan"
    shutil.copytree(session, bad)
    ply = bad / "spatial_mesh.ply"
    data = bytearray(ply.read_bytes())
    start = data.index(b"end_header\n") + len(b"end_header\n")
    old_sha = hashlib.sha256(data).hexdigest()
    data[start:start + 4] = np.array([np.nan], "<f4").tobytes()  # first vertex x
    ply.write_bytes(bytes(data))
    manifest = bad / "session.toml"  # keep the checksum right: the NaN is the only fault
    manifest.write_text(manifest.read_text().replace(old_sha,
                                                     hashlib.sha256(data).hexdigest()))
    result = _run(str(bad), "--density", "small")
    assert result.exit_code == 1
    assert "error:" in result.stderr and "Traceback" not in result.output
    assert "non-finite" in result.stderr


def test_config_file_settings_are_used_and_bad_keys_named(tmp_path, session) -> None:
    cfg = tmp_path / "hgcli.toml"
    cfg.write_text("[register]\nmls = false\nlevels_m = [0.04, 0.01]\nsamples = 40000\n")
    result = _run(str(session), "--config", str(cfg))
    assert result.exit_code == 0, result.output
    written = load_registration(session).config
    assert written["mls"] is False and written["levels_m"] == [0.04, 0.01]
    assert written["samples"] == 40000
    cfg.write_text("[register]\nicp_speed = 3\n")
    bad = _run(str(session), "--config", str(cfg))
    assert bad.exit_code == 1 and "icp_speed" in bad.stderr
