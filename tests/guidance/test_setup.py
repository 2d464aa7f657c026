"""The drivers' one setup: offline ``guide`` and ``guide --realtime`` refuse and warn alike.

Each case is a session with one fault: a registration that failed its own verdict, seed
joints outside the robot's limits, joint names that differ from the robot's. Both drivers
are run on it through the library and through the CLI; a refusal is one line and exit 1
with nothing written, a warning reaches both reports.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import GuidanceError
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.pipeline import guide_session
from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.guidance.setup import load_inputs
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import Registration, load_registration, save_registration
from hgcli.session.store import load_session
from tests.guidance.streams import push_session, write_session

runner = CliRunner()
FAST = RealtimeOptions(speed=20.0)
NAMES_WARNING = "the session's joint names differ from the robot's; matched by order"


def _files(d: Path) -> set[str]:
    """The session's files, but the verification stamps a read may leave (not an output)."""
    from hgcli.session.verify import SIDECAR

    return {p.name for p in d.iterdir()} - {SIDECAR}


@pytest.fixture(scope="module")
def kr5_module() -> RobotModel:
    from hgcli.robot import load_robot

    return load_robot("kr5_arc")


@pytest.fixture(scope="module")
def push(tmp_path_factory: pytest.TempPathFactory, kr5_module: RobotModel) -> Path:
    session, _ = push_session(tmp_path_factory.mktemp("setup") / "push", kr5_module,
                              seconds=1.0)
    return session


def _variant(push: Path, out: Path, robot: RobotModel, **kw: object) -> Path:
    s = load_session(push)
    q0 = np.asarray(kw.pop("q0", s.manifest.joints_at_seed), np.float64)
    return write_session(out, robot, s.hands, q0, np.eye(4), **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def failed_registration(push: Path, tmp_path_factory: pytest.TempPathFactory,
                        kr5_module: RobotModel) -> Path:
    d = _variant(push, tmp_path_factory.mktemp("failed") / "s", kr5_module)
    reg = load_registration(d)
    save_registration(d, Registration(reg.robot_base2world, reg.method, False,
                                      verdict={"ok": False, "reasons": ["two poses tie"]}))
    return d


@pytest.fixture(scope="module")
def outside_limits(push: Path, tmp_path_factory: pytest.TempPathFactory,
                   kr5_module: RobotModel) -> Path:
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    q0[0] = kr5_module.upper[0] + 0.05        # 3 degrees past A1's limit
    return _variant(push, tmp_path_factory.mktemp("limits") / "s", kr5_module, q0=q0)


@pytest.fixture(scope="module")
def renamed(push: Path, tmp_path_factory: pytest.TempPathFactory,
            kr5_module: RobotModel) -> Path:
    return _variant(push, tmp_path_factory.mktemp("names") / "s", kr5_module,
                    joint_names=tuple(f"axis_{i}" for i in range(1, 7)))


REFUSALS = [("failed_registration", "the registration failed (two poses tie)"),
            ("outside_limits", "outside the robot's limits")]


@pytest.mark.parametrize(("case", "words"), REFUSALS)
def test_both_drivers_refuse_through_the_library(case: str, words: str,
                                                 request: pytest.FixtureRequest) -> None:
    session: Path = request.getfixturevalue(case)
    cfg = GuideConfig()
    with pytest.raises(GuidanceError, match=words.replace("(", r"\(").replace(")", r"\)")):
        load_inputs(session, cfg)
    with pytest.raises(GuidanceError) as offline:
        guide_session(session, cfg)
    with pytest.raises(GuidanceError) as live:
        run_realtime(session, cfg, FAST)
    assert str(live.value) == str(offline.value)
    assert words in str(live.value)


@pytest.mark.parametrize(("case", "words"), REFUSALS)
@pytest.mark.parametrize("extra", [[], ["--realtime", "--speed", "20"]],
                         ids=["offline", "realtime"])
def test_both_drivers_refuse_through_the_cli(case: str, words: str, extra: list[str],
                                             request: pytest.FixtureRequest) -> None:
    session: Path = request.getfixturevalue(case)
    before = _files(session)
    out = runner.invoke(app, ["guide", str(session), *extra])
    assert out.exit_code == 1, out.output
    assert words in out.output
    assert len(out.output.strip().splitlines()) == 1, out.output
    assert _files(session) == before


def test_an_explicit_base_pose_bypasses_a_failed_registration(failed_registration: Path,
                                                              push: Path) -> None:
    inp = load_inputs(failed_registration, GuideConfig(), base2world=np.eye(4))
    assert inp.registration_sha256 == ""
    assert np.array_equal(inp.base2world, np.eye(4))
    good = load_inputs(push, GuideConfig())
    assert len(good.registration_sha256) == 64


def test_seed_on_a_limit_within_the_tolerance_is_taken_onto_it(
        push: Path, tmp_path: Path, kr5_module: RobotModel) -> None:
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    q0[1] = kr5_module.lower[1] - 5e-7
    inp = load_inputs(_variant(push, tmp_path / "s", kr5_module, q0=q0), GuideConfig())
    assert inp.q0[1] == kr5_module.lower[1]
    assert inp.q0[0] == q0[0]


@pytest.mark.parametrize("extra", [[], ["--realtime", "--speed", "20"]],
                         ids=["offline", "realtime"])
def test_both_drivers_warn_about_joint_names(renamed: Path, extra: list[str]) -> None:
    out = runner.invoke(app, ["guide", str(renamed), "--json", *extra])
    assert out.exit_code == 0, out.output
    report = json.loads(out.stdout)
    assert NAMES_WARNING in report["warnings"]
    assert load_inputs(renamed, GuideConfig()).warnings == (NAMES_WARNING,)
