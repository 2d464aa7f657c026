"""Fixtures: a session holding a short guided trajectory, and rsi-sim in its own process."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from hgcli.robot import load_robot
from hgcli.robot.model import RobotModel

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "sessions" / "kr5_push_a1"
KRL_START = np.radians([0.0, -90.0, 90.0, 0.0, 90.0, 0.0])


@pytest.fixture(scope="session")
def kr5() -> RobotModel:
    return load_robot("kr5_arc")


def make_trajectory(robot: RobotModel, q0: np.ndarray, targets: list[np.ndarray],
                    seconds_each: float = 0.6) -> np.ndarray:
    """Commands (M, n) at 250 Hz from rest at q0 through ``targets`` by the guide's command
    generator (within every limit and 250 mm/s by construction), ending at rest."""
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.trajectory import CommandGenerator
    from hgcli.guidance.zones import build_zones

    cfg = GuideConfig()
    gen = CommandGenerator(robot, cfg, q0, build_zones(robot, cfg.zone_margin_m))
    rows = []
    for target in targets:
        for _ in range(round(seconds_each * 250)):
            rows.append(gen.update(target)[0].copy())
    while gen.moving:
        rows.append(gen.step()[0].copy())
    rows.append(gen.step()[0].copy())
    return np.array(rows)


def save_session(dest: Path, robot: RobotModel, position: np.ndarray) -> Path:
    """A copy of the shipped session with ``position`` (M, n) as its trajectory."""
    from hgcli.session.artifacts import Trajectory, save_trajectory

    shutil.copytree(SHIPPED, dest)
    m, n = position.shape
    dt = 0.004
    vel = np.gradient(position, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    traj = Trajectory(joint_names=robot.joint_names, link_names=(), rate_hz=250.0,
                      t_ns=np.arange(m, dtype=np.int64) * 4_000_000, position=position,
                      velocity=vel, acceleration=acc, gain=np.ones(m),
                      frame_t_ns=np.zeros(0, np.int64), frame_target=np.zeros((0, n)),
                      frame_link=np.zeros((0, 2), np.int16))
    save_trajectory(dest, traj)
    return dest


@pytest.fixture(scope="session")
def moving_session(tmp_path_factory: pytest.TempPathFactory, kr5: RobotModel) -> Path:
    """A trajectory that starts 2-3 degrees from the KRL start pose and moves every axis."""
    start = KRL_START + np.radians([2.0, 1.5, -2.0, 3.0, -2.5, 3.0])
    position = make_trajectory(kr5, start, [start + np.radians([6, -4, 5, 8, -6, 10]),
                                            start + np.radians([-3, 2, -2, -4, 3, -5])])
    position = np.concatenate([np.repeat(start[None], 5, axis=0), position])
    return save_session(tmp_path_factory.mktemp("drive") / "s", kr5, position)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SimProcess:
    """``hgcli rsi-sim`` in another process; :meth:`result` waits and loads its npz."""

    def __init__(self, port: int, out: Path, *args: str) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hgcli", "rsi-sim", "--target", f"127.0.0.1:{port}",
             "--out", str(out), "--json", "--connect-timeout", "60", "--priority", "20", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def result(self, timeout: float = 120.0) -> dict[str, np.ndarray]:
        stdout, stderr = self.proc.communicate(timeout=timeout)
        assert self.proc.returncode == 0, stderr
        with np.load(self.out) as npz:
            data = {k: npz[k] for k in npz.files}
        data["stdout"] = np.str_(stdout)
        return data

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def sim(tmp_path: Path) -> Iterator[Callable[..., SimProcess]]:
    """Starts ``rsi-sim`` sending to a port, with extra options; killed at the end."""
    started: list[SimProcess] = []

    def start(port: int, *args: str) -> SimProcess:
        started.append(SimProcess(port, tmp_path / f"sim{len(started)}.npz", *args))
        return started[-1]

    yield start
    for s in started:
        s.kill()
