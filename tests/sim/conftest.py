"""Shared simulated sessions for the simulate tests (made once per test run, small)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hgcli.robot import RobotModel, load_robot
from hgcli.sim import SimulateConfig, simulate


@pytest.fixture(scope="session")
def kr5() -> RobotModel:
    return load_robot("kr5_arc")


def _make(tmp_path_factory: pytest.TempPathFactory, name: str, **kw: object) -> Path:
    out = tmp_path_factory.mktemp("sim") / name
    return simulate(SimulateConfig(**kw), out)  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def push_a1(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory, "push_a1", scenario="push-a1", seed_rng=3)


@pytest.fixture(scope="session")
def dropouts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory, "dropouts", scenario="dropouts", seed_rng=4)


@pytest.fixture(scope="session")
def drag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory, "drag", scenario="drag-tool", seed_rng=5)


@pytest.fixture(scope="session")
def two_hands(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory, "two", scenario="two-hands", seed_rng=6, pinch=True,
                 control_point="pinch", hand_rate_hz=60.0)
