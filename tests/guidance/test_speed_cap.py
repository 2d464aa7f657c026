"""The 250 mm/s of hand guiding can be lowered, never raised without a loud override.

A configuration once set ``cartesian_speed_limit_m_s = 5.0``, the robot moved at 285 mm/s,
and both the guide summary and the export check said "ok". Now such a limit is refused
unless ``--unsafe-speed`` is given; then it is reported, recorded in the trajectory, and
export refuses the trajectory without ``--force``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import ConfigError
from hgcli.guidance.config import GuideConfig
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_trajectory
from tests.io.scenario import make_session

from .beyond_sessions import HOME, tool_push, track, write

KR5 = load_robot("kr5_arc")
runner = CliRunner()


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    t, right = tool_push(KR5, 0.8, np.array([0.0, 0.2, 0.0]), still_s=0.2)
    return write(tmp_path_factory.mktemp("cap") / "s", KR5, track(t, right), HOME)


def _config(tmp_path: Path, limit: float) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(f"[guide]\ncartesian_speed_limit_m_s = {limit}\nmode = \"ee\"\n")
    return path


def test_a_limit_above_hand_guiding_is_refused(session: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"above the 0\.25 m/s"):
        GuideConfig(cartesian_speed_limit_m_s=5.0).validate()
    res = runner.invoke(app, ["guide", str(session), "--config", str(_config(tmp_path, 5.0))])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--unsafe-speed" in lines[0], res.output


def test_a_lower_limit_is_fine(session: Path, tmp_path: Path) -> None:
    GuideConfig(cartesian_speed_limit_m_s=0.1).validate()
    GuideConfig(cartesian_speed_limit_m_s=0.25).validate()


def test_the_override_is_loud_recorded_and_refused_by_export(session: Path,
                                                             tmp_path: Path) -> None:
    res = runner.invoke(app, ["guide", str(session), "--config", str(_config(tmp_path, 0.4)),
                              "--unsafe-speed"])
    assert res.exit_code == 0, res.output
    assert "UNSAFE SPEED" in res.stderr
    traj = load_trajectory(session)
    assert traj.config["unsafe_speed"] is True
    assert traj.config["cartesian_speed_limit_m_s"] == 0.4
    doc = tomllib.loads((session / "trajectory.toml").read_text())
    assert doc["config"]["unsafe_speed"] is True
    out = tmp_path / "x.mcap"
    res = runner.invoke(app, ["export", str(session), "--out", str(out)])
    assert res.exit_code == 1
    assert "--unsafe-speed" in res.output and not out.exists()
    res = runner.invoke(app, ["export", str(session), "--out", str(out), "--force", "--json"])
    assert res.exit_code == 0, res.output
    assert out.exists()


def test_export_refuses_a_trajectory_that_went_faster_than_hand_guiding(tmp_path: Path
                                                                        ) -> None:
    s = make_session(tmp_path, "fast", duration_s=0.5)
    path = s / "trajectory.toml"
    doc = tomllib.loads(path.read_text())
    doc.setdefault("summary", {}).setdefault("safety", {})["max_link_speed_m_s"] = 0.285
    path.write_text(tomli_w.dumps(doc))
    res = runner.invoke(app, ["export", str(s), "--out", str(tmp_path / "f.mcap")])
    assert res.exit_code == 1
    assert "285 mm/s" in res.output
