"""Registration with a URDF whose meshes are .dae/.stl files behind package:// URIs."""

from __future__ import annotations

import re
import shutil

import numpy as np
import trimesh
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.registration.seeded import yaw_about
from hgcli.robot.description import resolve_robot_path
from tests.registration.scenes import write_session


def _ros_package(root):
    """The built-in robot as a ROS package: visual meshes as COLLADA, collision as STL."""
    src = resolve_robot_path("kr5_arc")
    pkg = root / "src" / "kr5_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "package.xml").write_text("<package format='2'><name>kr5_description</name>"
                                     "<version>0.0.0</version></package>")
    shutil.copytree(src.parent / "meshes" / "collision", pkg / "meshes" / "collision")
    (pkg / "meshes" / "visual").mkdir()
    for stl in sorted((src.parent / "meshes" / "visual").glob("*.stl")):
        mesh = trimesh.load(stl, force="mesh")
        (pkg / "meshes" / "visual" / f"{stl.stem}.dae").write_bytes(
            trimesh.exchange.dae.export_collada(mesh))
    text = src.read_text()
    text = re.sub(r'filename="meshes/visual/(\w+)\.stl"',
                  r'filename="package://kr5_description/meshes/visual/\1.dae"', text)
    text = text.replace('filename="meshes/collision/',
                        'filename="package://kr5_description/meshes/collision/')
    assert "package://" in text and ".dae" in text
    urdf = pkg / "urdf" / "kr5.urdf"
    urdf.write_text(text)
    return urdf


def test_register_with_dae_and_stl_meshes_through_package_uris(tmp_path, kr5, cell) -> None:
    urdf = _ros_package(tmp_path / "ws")
    seed = yaw_about(cell.base2world, -35.0)
    seed[:2, 3] += [-0.1, 0.15]
    session = write_session(tmp_path / "s", cell.mesh, kr5, cell.joints, seed, cell.base2world)
    runner = CliRunner()
    missing = runner.invoke(app, ["register", str(session), "--robot", str(urdf)])
    assert missing.exit_code == 1 and "package" in missing.stderr  # no --package-path
    result = runner.invoke(app, ["register", str(session), "--robot", str(urdf),
                                 "--package-path", str(tmp_path / "ws"), "--samples", "60000",
                                 "--json"])
    assert result.exit_code == 0, result.output
    import json

    report = json.loads(result.stdout)
    assert report["ground_truth_error"]["translation_m"] < 0.004
    assert report["ground_truth_error"]["rotation_deg"] < 0.3
    assert np.isfinite(report["metrics"]["rms_m"])
