"""Loading robots: built-in names, any URDF, package:// meshes, and errors people can act on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hgcli.errors import RobotError
from hgcli.robot import load_robot
from hgcli.robot.meshes import link_mesh
from tests.robot.urdfs import KR5_DIR, write_packaged_kr5


def hgcli(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None
          ) -> subprocess.CompletedProcess[str]:
    full_env = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "hgcli", *args], capture_output=True,
                          text=True, env=full_env, cwd=cwd, check=False)


def test_packaged_urdf_with_ros_package_path_gives_same_robot(tmp_path: Path) -> None:
    urdf = write_packaged_kr5(tmp_path, mesh_formats={"link_2": ".dae", "link_3": ".obj"})
    with pytest.raises(RobotError, match="package 'kr5_support' not found"):
        load_robot(urdf)
    packaged = load_robot(urdf, package_paths=[tmp_path / "src"])
    builtin = load_robot("kr5_arc")
    q = np.radians([10, -80, 70, 5, 20, -15])
    np.testing.assert_allclose(packaged.fk(q), builtin.fk(q), atol=1e-12)
    for link in ("link_2", "link_3", "link_4"):
        a = link_mesh(packaged, link, "visual")
        b = link_mesh(builtin, link, "visual")
        assert a is not None and b is not None
        np.testing.assert_allclose(a.bounds, b.bounds, atol=1e-5, err_msg=link)
        assert a.area == pytest.approx(b.area, rel=1e-4)


def test_cli_on_packaged_urdf_through_ros_package_path(tmp_path: Path) -> None:
    urdf = write_packaged_kr5(tmp_path, mesh_formats={"link_1": ".dae"})
    env = {"ROS_PACKAGE_PATH": str(tmp_path / "src")}
    fk = hgcli("robot", "fk", str(urdf), "--joints", "0,-90,90,0,0,0", "--deg", "--json", env=env)
    assert fk.returncode == 0, fk.stderr
    report = json.loads(fk.stdout)
    np.testing.assert_allclose(report["tip"]["position"], [0.915, 0.0, 1.120], atol=1e-3)
    show = hgcli("robot", "show", str(urdf), "--json", env=env)
    assert show.returncode == 0, show.stderr
    links = {lk["name"]: lk for lk in json.loads(show.stdout)["links"]}
    assert links["link_1"]["visual_files"][0].endswith("link_1.dae")
    assert links["link_1"]["visual_triangles"] > 100
    # --package-path works as well as the environment variable.
    fk2 = hgcli("robot", "fk", str(urdf), "-p", str(tmp_path / "src"), "--joints",
                "0,0,0,0,0,0", "--json")
    assert fk2.returncode == 0, fk2.stderr
    np.testing.assert_allclose(json.loads(fk2.stdout)["tip"]["position"], [1.515, 0, 0.52],
                               atol=1e-3)


@pytest.mark.parametrize(("deg", "xyz"), [
    ("0,-90,90,0,0,0", (0.915, 0.0, 1.120)),
    ("30,-60,45,20,-30,60", (0.9885, -0.548, 1.274)),
])
def test_cli_fk_json_on_builtin(deg: str, xyz: tuple[float, ...]) -> None:
    out = hgcli("robot", "fk", "kr5_arc", "--joints", deg, "--deg", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    np.testing.assert_allclose(report["tip"]["position"], xyz, atol=1e-3)
    assert report["joint_names"] == [f"joint_a{i}" for i in range(1, 7)]
    assert set(report["links"]) >= {"base_link", "link_6", "flange", "tool0"}


def test_cli_fk_beyond_the_limits_computes_and_warns_in_one_line() -> None:
    out = hgcli("robot", "fk", "kr5_arc", "--joints", "20,-90,90,370,30,-400", "--deg",
                "--json")
    assert out.returncode == 0, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    # the limits are the reference sheet's: ±350° for A4 and A6
    assert "joint_a4 = 370° is outside its limits [-350, 350]°" in lines[0]
    assert "joint_a6 = -400° is outside its limits [-350, 350]°" in lines[0]
    assert "joint_a1" not in lines[0] and "joint_a5" not in lines[0]
    report = json.loads(out.stdout)
    assert not report["within_limits"]
    assert [o["joint"] for o in report["outside_limits"]] == ["joint_a4", "joint_a6"]
    # computed all the same: a turn of 360° on A4 and A6 is the same pose
    same = hgcli("robot", "fk", "kr5_arc", "--joints", "20,-90,90,10,30,-40", "--deg", "--json")
    assert same.returncode == 0 and same.stderr == ""
    np.testing.assert_allclose(report["tip"]["matrix"], json.loads(same.stdout)["tip"]["matrix"],
                               atol=1e-9)
    rad = hgcli("robot", "fk", "kr5_arc", "--joints", "3,0,0,0,0,0")
    assert rad.returncode == 0
    assert "joint_a1 = 3 rad is outside its limits [-2.705, 2.705] rad" in rad.stderr  # ±155°


def _broken_inputs(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    malformed = tmp_path / "malformed.urdf"
    malformed.write_text('<robot name="x"><link name="a"></robot>')
    no_mesh = tmp_path / "no_mesh" / "kr5_arc.urdf"
    no_mesh.parent.mkdir()
    no_mesh.write_text((KR5_DIR / "kr5_arc.urdf").read_text())
    not_urdf = tmp_path / "notes.urdf"
    not_urdf.write_text("<html><body/></html>")
    return {
        "missing file": (["robot", "show", str(tmp_path / "nope.urdf")], "not found"),
        "malformed xml": (["robot", "show", str(malformed)], "malformed XML"),
        "missing mesh": (["robot", "fk", str(no_mesh), "--joints", "0,0,0,0,0,0"],
                         "not found at"),
        "not a urdf": (["robot", "show", str(not_urdf)], "not a URDF"),
        "joint count": (["robot", "fk", "kr5_arc", "--joints", "0,0,0"], "has 6 joints"),
    }


@pytest.mark.parametrize("case", ["missing file", "malformed xml", "missing mesh",
                                  "not a urdf", "joint count"])
def test_bad_robot_input_gives_one_clear_line(tmp_path: Path, case: str) -> None:
    args, expected = _broken_inputs(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    out = hgcli(*args, cwd=tmp_path)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("error:") and expected in lines[0]
    assert "Traceback" not in out.stderr and out.stdout == ""
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_debug_flag_shows_the_traceback(tmp_path: Path) -> None:
    out = hgcli("--debug", "robot", "show", str(tmp_path / "nope.urdf"))
    assert out.returncode == 1 and "Traceback" in out.stderr


def test_bad_joint_text_is_a_usage_error() -> None:
    out = hgcli("robot", "fk", "kr5_arc", "--joints", "a,b,c,d,e,f")
    assert out.returncode == 2


def test_default_tip_is_end_of_longest_chain(tmp_path: Path) -> None:
    urdf = tmp_path / "branch.urdf"
    urdf.write_text(
        '<robot name="b"><link name="base"/><link name="a"/><link name="b1"/><link name="b2"/>'
        '<link name="cam"/>'
        '<joint name="ja" type="revolute"><parent link="base"/><child link="a"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '<joint name="jb1" type="revolute"><parent link="a"/><child link="b1"/>'
        '<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '<joint name="jb2" type="revolute"><parent link="b1"/><child link="b2"/>'
        '<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '<joint name="jc" type="fixed"><parent link="a"/><child link="cam"/>'
        '<origin xyz="0.1 0 0"/></joint></robot>'
    )
    robot = load_robot(urdf)
    assert robot.tip_link == "b2" and robot.dof == 3
    # The off-chain camera rides on link a.
    assert robot.link_segment["cam"] == robot.link_segment["a"] == 1
    np.testing.assert_allclose(robot.link_pose([0.5, 0, 0], "cam")[:3, 3],
                               [0.1 * np.cos(0.5), 0.1 * np.sin(0.5), 0.0], atol=1e-12)
    assert load_robot(urdf, tip_link="b1").dof == 2


def test_named_materials_defined_at_robot_level_give_colours() -> None:
    robot = load_robot("kr5_arc")
    # kr5_arc.urdf defines kuka_orange and kuka_black once and names them in each visual.
    assert robot.visuals["base_link"][0].rgba == pytest.approx((0.05, 0.05, 0.05, 1.0))
    assert robot.visuals["link_2"][0].rgba == pytest.approx((0.96, 0.47, 0.0, 1.0))


def test_robot_show_says_the_built_in_geometry_is_approximate() -> None:
    from hgcli.robot.report import describe

    note = describe(load_robot("kr5_arc"))["geometry_note"]
    # the figures of robots/kr5_arc/README.md, measured against the real CAD
    assert "approximate" in note and "p90 57-58 mm" in note and "p99 162 mm" in note
    assert "kuka_kr5_support" in note and "--robot URDF -p DIR" in note
