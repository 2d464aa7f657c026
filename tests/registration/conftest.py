from __future__ import annotations

import numpy as np
import pytest

from hgcli.robot import RobotModel, load_robot
from tests.registration.scenes import Cell, make_cell


@pytest.fixture(scope="session")
def kr5() -> RobotModel:
    return load_robot("kr5_arc")


@pytest.fixture(scope="session")
def cell(kr5: RobotModel) -> Cell:
    """A cell with a table 5 cm from the robot (coarse triangles, 3 mm noise, outliers)."""
    return make_cell(kr5, seed=3, table_gap=0.05, edge=0.05)


@pytest.fixture(scope="session")
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
