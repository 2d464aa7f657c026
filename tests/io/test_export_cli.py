"""``hgcli export`` on bad input: one clear line, exit 1, nothing half-written."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.session.artifacts import Registration, save_registration
from tests.io.scenario import BASE2WORLD, make_session


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


def test_export_json_report(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    res = _run("export", str(d), "--format", "rosbag2", "--start-time",
               "2026-12-14T08:00:00Z", "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    out = report["outputs"][0]
    assert out["format"] == "rosbag2" and Path(out["path"]).is_dir()
    assert out["topics"]["/joint_states"]["count"] == 501
    assert report["safety"]["ok"] is True


def test_missing_trajectory(tmp_path: Path) -> None:
    d = make_session(tmp_path, trajectory=False)
    res = _run("export", str(d))
    assert res.exit_code == 1
    assert "has no trajectory" in res.output and "hgcli guide" in res.output
    assert "Traceback" not in res.output


def test_stale_trajectory(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    moved = BASE2WORLD.copy()
    moved[0, 3] += 0.01
    save_registration(d, Registration(robot_base2world=moved, method="again", success=True))
    res = _run("export", str(d))
    assert res.exit_code == 1 and "stale" in res.output
    assert not (d / "exports").exists()


def test_output_folder_not_writable(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where a folder should be")
    res = _run("export", str(d), "--format", "mcap", "--out", str(blocker / "x.mcap"))
    assert res.exit_code == 1 and "cannot write" in res.output
    if os.geteuid() != 0:  # root ignores permissions
        ro = tmp_path / "read_only"
        ro.mkdir()
        ro.chmod(0o555)
        res = _run("export", str(d), "--format", "rosbag1", "--out", str(ro / "x.bag"))
        assert res.exit_code == 1 and "cannot write" in res.output
        assert _leftovers(ro) == []


def test_limit_violation_exit_code_and_force(tmp_path: Path) -> None:
    d = make_session(tmp_path, scale=6.0)
    res = _run("export", str(d), "--format", "rosbag1")
    assert res.exit_code == 1
    assert "breaks the robot's limits on a 4 ms controller" in res.output
    assert "--force" in res.output
    assert _leftovers(d / "exports") == []
    res = _run("export", str(d), "--format", "rosbag1", "--force", "--json")
    assert res.exit_code == 0
    report = json.loads(res.stdout)
    assert report["forced"] is True and report["safety"]["violations"]


def test_usage_errors_exit_2(tmp_path: Path) -> None:
    d = make_session(tmp_path, trajectory=False)
    assert _run("export", str(d), "--format", "zip").exit_code == 2
    assert _run("export", str(d), "--rate-check", "1ms").exit_code == 2
    assert _run("export", str(d), "--compression", "zip").exit_code == 2
    assert _run("export", str(d), "--storage", "rocks").exit_code == 2
    assert _run("export").exit_code == 2


def test_unknown_target_and_profile_for_another_robot(tmp_path: Path) -> None:
    """Bad targets: one line, exit 1, nothing written."""
    d = make_session(tmp_path)
    res = _run("export", str(d), "--target", "ros3")
    assert res.exit_code == 1
    assert "unknown target 'ros3'" in res.output and "--list-targets" in res.output
    other = tmp_path / "ur.toml"
    other.write_text('ros_version = 2\ndistro = "jazzy"\ncontroller = "jtc"\n'
                     'trajectory_topic = "/jtc/joint_trajectory"\ncycle_s = 0.002\n'
                     'zero_end_velocity = true\n[joints]\nshoulder_pan_joint = "a"\n')
    res = _run("export", str(d), "--target", str(other))
    assert res.exit_code == 1
    assert "names joint(s) the robot lacks: shoulder_pan_joint" in res.output
    res = _run("export", str(d), "--format", "rosbag1", "--target", "ros2-jtc")
    assert res.exit_code == 1 and "for ROS 2" in res.output
    for r in (res,):
        assert "Traceback" not in r.output and len(r.output.strip().splitlines()) <= 2
    assert _leftovers(d / "exports") == []


def test_list_targets() -> None:
    res = _run("export", "--list-targets", "--json")
    assert res.exit_code == 0
    targets = {t["name"]: t for t in json.loads(res.stdout)["targets"]}
    assert set(targets) == {"ros1-rsi", "ros2-kuka-drivers", "ros2-jtc"}
    assert list(targets["ros2-kuka-drivers"]["joints"].values()) == [
        f"joint_{i}" for i in range(1, 7)]
    table = _run("export", "--list-targets")
    assert table.exit_code == 0 and "export targets (--target)" in table.output


@pytest.mark.parametrize(("fmt", "where", "storage"), [
    ("rosbag2", "rosbags.rosbag2.storage_sqlite3.Sqlite3Writer.write", "sqlite3"),
    ("rosbag2", "mcap.writer.Writer.add_message", "mcap"),
    ("rosbag1", "rosbags.rosbag1.Writer.write", "mcap"),
    ("mcap", "mcap.writer.Writer.add_message", "mcap"),
])
def test_full_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str,
                   where: str, storage: str) -> None:
    import importlib

    d = make_session(tmp_path)
    module_name, cls_name, meth = where.rsplit(".", 2)
    cls = getattr(importlib.import_module(module_name), cls_name)
    original = getattr(cls, meth)
    calls = {"n": 0}

    def full(*args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        if calls["n"] > 200:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return original(*args, **kwargs)

    monkeypatch.setattr(cls, meth, full)
    res = _run("export", str(d), "--format", fmt, "--storage", storage)
    assert res.exit_code == 1, res.output
    assert "No space left on device" in res.output and "Traceback" not in res.output
    assert _leftovers(d / "exports") == []
