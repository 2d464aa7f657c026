"""The ROS 1 bags against the real ROS 1 (Debian 12's ros_comm): rosbag info and check,
rosbag.Bag reading every message, and rosbag play into a roscore with a rospy listener."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgcli.io.export import export_session
from hgcli.io.profiles import BUILTIN_PROFILES
from hgcli.session.artifacts import load_trajectory
from tests.io.ros1_env import require_ros1, ros_env, roscore, run_system_python
from tests.io.scenario import make_session

START = 1_765_700_000_000_000_000
COMMAND = BUILTIN_PROFILES["ros1-rsi"].trajectory_topic


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    require_ros1()
    root = tmp_path_factory.mktemp("ros1")
    d = make_session(root)
    paths = {}
    for comp in ("lz4", "bz2", "none"):
        rep = export_session(d, ["rosbag1"], out=root / f"s_{comp}.bag", start_ns=START,
                             compression=comp)  # type: ignore[arg-type]
        paths[comp] = rep.results[0].path
    counts = {t: i["count"] for t, i in rep.results[0].topics.items()}
    return {"dir": d, "root": root, "paths": paths, "counts": counts,
            "traj": load_trajectory(d)}


@pytest.mark.parametrize("comp", ["lz4", "bz2", "none"])
def test_rosbag_info_and_check(bags: dict[str, Any], comp: str) -> None:
    env = ros_env(bags["root"])
    path = str(bags["paths"][comp])
    info = subprocess.run(["rosbag", "info", "--yaml", path], env=env, capture_output=True,
                          text=True, timeout=60, check=True).stdout
    assert f"compression: {comp}" in info
    topics = dict(re.findall(r"- topic: (\S+)\n\s+type: \S+\n\s+messages: (\d+)", info))
    assert {t: int(n) for t, n in topics.items()} == bags["counts"]
    assert re.search(r"^start: 1765700000\.0+$", info, re.M)
    check = subprocess.run(["rosbag", "check", path], env=env, capture_output=True,
                           text=True, timeout=120, check=False)
    assert check.returncode == 0, check.stderr
    out = check.stdout
    assert "Cannot" not in out and "ERROR" not in out.upper()
    # Any "migration" listed is between identical types (the same md5): the definitions
    # differ from the installed ones only by the .msg files' comments.
    for old, md5_old, new, md5_new in re.findall(
            r"From:\s+(\S+) \[(\w+)\]\s+To:\s+(\S+) \[(\w+)\]", out):
        assert (old, md5_old) == (new, md5_new)
    assert "Bag file does not need any migrations" in out or "All rules defined" in out


@pytest.mark.parametrize("comp", ["lz4", "bz2", "none"])
def test_rosbag_api_reads_every_message(bags: dict[str, Any], comp: str) -> None:
    res = run_system_python("read_bag.py", str(bags["paths"][comp]),
                            env=ros_env(bags["root"]))
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout)
    matches = got.pop("definitions_match")
    assert matches and all(matches.values()), matches
    assert {t: r["count"] for t, r in got.items()} == bags["counts"]
    traj = bags["traj"]
    js = got["/joint_states"]
    assert js["names"] == [f"joint_a{i}" for i in range(1, 7)]
    np.testing.assert_array_equal(js["log_ns"], traj.t_ns + START)
    np.testing.assert_array_equal(js["stamp_ns"], traj.t_ns + START)
    np.testing.assert_array_equal(np.array(js["positions"]), traj.position)
    cmd = got[COMMAND]
    assert cmd["type"] == "trajectory_msgs/JointTrajectory"
    np.testing.assert_array_equal(np.array(cmd["positions"]), traj.position[::25])
    assert min(min(r["log_ns"]) for r in got.values()) >= START  # nothing before TIME_MIN
    assert "world>base_link" in got["/tf_static"]["names"]
    assert "base_link>base" in got["/tf_static"]["names"]


@pytest.mark.parametrize("comp", ["lz4", "none"])
def test_rosbag_play_reaches_a_rospy_listener(bags: dict[str, Any], comp: str) -> None:
    expected = bags["counts"][COMMAND]
    home = bags["root"] / f"home_{comp}"
    home.mkdir()
    out = home / "got.json"
    with roscore(home) as env:
        listener = subprocess.Popen(
            ["/usr/bin/python3", str(Path(__file__).parent / "ros1" / "listen.py"), COMMAND,
             str(expected), str(out), "60"], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        try:
            assert listener.stdout is not None
            assert listener.stdout.readline().strip() == "ready"
            # -d: time for the listener to connect to each newly advertised topic
            play = subprocess.run(["rosbag", "play", "-q", "-d", "3", str(bags["paths"][comp])],
                                  env=env, capture_output=True, text=True, timeout=120,
                                  check=False)
            assert play.returncode == 0
            assert "FATAL" not in play.stdout + play.stderr, play.stderr[-2000:]
            listener.wait(timeout=90)
        finally:
            if listener.poll() is None:
                listener.kill()
    got = json.loads(out.read_text())
    assert got["robot_description"], "the latched /robot_description never arrived"
    assert got["tf_static"] and "world>base_link" in got["tf_static"][0]
    assert len(got["trajectory"]) == expected
    names = BUILTIN_PROFILES["ros1-rsi"].joint_names([f"joint_a{i}" for i in range(1, 7)])
    assert all(m["names"] == list(names) for m in got["trajectory"])
    np.testing.assert_array_equal([m["first"] for m in got["trajectory"]],
                                  bags["traj"].position[::25])


def _description(bags: dict[str, Any]) -> tuple[Path, Path]:
    """The exported package and its URDF (the one /robot_description carries)."""
    package = next((bags["root"] / "share").iterdir())
    if package.name == "ament_index":
        package = next(p for p in (bags["root"] / "share").iterdir() if p.name != "ament_index")
    return package, package / "urdf" / "kuka_kr5_arc.urdf"


def test_every_mesh_uri_resolves_through_resource_retriever(bags: dict[str, Any]) -> None:
    """With ROS_PACKAGE_PATH at the exports folder, ROS 1's resource_retriever (rviz's
    loader) fetches every mesh of /robot_description, byte for byte the robot's own."""
    import hashlib

    from hgcli.robot import load_robot

    res = run_system_python("read_bag.py", str(bags["paths"]["none"]),
                            env=ros_env(bags["root"]))
    description = json.loads(res.stdout)["/robot_description"]["names"][0]
    package, urdf = _description(bags)
    assert urdf.read_text() == description
    env = ros_env(bags["root"], ROS_PACKAGE_PATH=str(bags["root"]))
    got = json.loads(run_system_python("resolve_meshes.py", str(urdf), env=env).stdout)
    robot = load_robot("kr5_arc")
    want = {}
    for geoms in (*robot.visuals.values(), *robot.collisions.values()):
        for g in geoms:
            assert g.uri is not None and g.path is not None
            want[f"package://{package.name}/{g.uri}"] = hashlib.sha256(
                g.path.read_bytes()).hexdigest()
    assert got == want
    # and without the package on the path nothing resolves: the test can fail
    bare = json.loads(run_system_python("resolve_meshes.py", str(urdf),
                                        env=ros_env(bags["root"])).stdout)
    assert all(v.startswith("error") for v in bare.values())


def test_robot_state_publisher_loads_the_description(bags: dict[str, Any]) -> None:
    _, urdf = _description(bags)
    home = bags["root"] / "home_rsp"
    home.mkdir()
    names = ",".join(BUILTIN_PROFILES["ros1-rsi"].joint_names(
        [f"joint_a{i}" for i in range(1, 7)]))
    with roscore(home) as env:
        res = run_system_python("static_frames.py", str(urdf), names, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout)
    assert got["alive"], got["log"]
    assert set(got["static"]) == {"base_link>base", "link_6>flange", "flange>tool0"}
    assert set(got["moving"]) == {"base_link>link_1", "link_1>link_2", "link_2>link_3",
                                  "link_3>link_4", "link_4>link_5", "link_5>link_6"}


def _orange_pixels(png: Path) -> tuple[int, tuple[int, int, int, int]]:
    """How many pixels are KUKA orange (the links' material), and their bounding box."""
    from PIL import Image

    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mask = (r > 120) & (r > g + 50) & (g > b + 20) & (b < 90)
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return 0, (0, 0, 0, 0)
    return int(mask.sum()), (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))


def test_rviz_draws_the_robot_from_the_bag(bags: dict[str, Any]) -> None:
    """rviz under Xvfb, with the exported package on ROS_PACKAGE_PATH, the description set
    from the package as docs/outputs.md says, and the bag playing: the robot is drawn
    (a silhouette of orange links), from the config the export writes."""
    import os
    import shutil
    import time

    require_ros1("rviz", "Xvfb", "import")
    package, urdf = _description(bags)
    home = bags["root"] / "home_rviz"
    home.mkdir()
    shot = home / "rviz.png"
    xvfb = subprocess.Popen(["Xvfb", "-displayfd", "1", "-screen", "0", "800x600x24",
                             "-nolisten", "tcp"], stdout=subprocess.PIPE, text=True)
    try:
        assert xvfb.stdout is not None
        display = f":{xvfb.stdout.readline().strip()}"
        with roscore(home) as core:
            env = {**core, "ROS_PACKAGE_PATH": str(bags["root"]), "DISPLAY": display,
                   "LIBGL_ALWAYS_SOFTWARE": "1", "XDG_RUNTIME_DIR": str(home)}
            subprocess.run(["rosparam", "set", "-t", str(urdf), "/robot_description"],
                           env=env, check=True, timeout=30)
            rviz = subprocess.Popen(["rviz", "-d", str(package / "rviz" / "hgcli.rviz")],
                                    env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL, start_new_session=True)
            play = subprocess.Popen(["rosbag", "play", "-l", "-q", str(bags["paths"]["lz4"])],
                                    env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL, start_new_session=True)
            try:
                count, box = 0, (0, 0, 0, 0)
                deadline = time.monotonic() + 90
                while time.monotonic() < deadline and count < 3000:
                    time.sleep(3)
                    subprocess.run(["import", "-window", "root", str(shot)], env=env,
                                   check=True, timeout=30)
                    count, box = _orange_pixels(shot)
                time.sleep(2)  # one more frame, so the picture shows the settled scene
                subprocess.run(["import", "-window", "root", str(shot)], env=env,
                               check=True, timeout=30)
            finally:
                for proc in (play, rviz):
                    os.killpg(proc.pid, 15)
                    proc.wait(timeout=20)
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=20)
    if os.environ.get("HGCLI_RVIZ_SHOT"):  # docs/images/outputs_rviz.png is made this way
        shutil.copy(shot, os.environ["HGCLI_RVIZ_SHOT"])
    count, box = _orange_pixels(shot)
    assert count >= 3000, f"rviz drew no robot ({count} orange pixels)"
    x0, y0, x1, y1 = box
    assert x0 > 340, "the silhouette is in the 3D view, not the panel"  # left dock: 340 px
    assert 60 < x1 - x0 < 460 and 60 < y1 - y0 < 500
