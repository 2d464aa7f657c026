"""The real ROS 1 from Debian's packages, run as subprocesses (it lives in the system's
Python, not in the project's venv): where it is, an environment on loopback, a roscore.

Without it the interop tests skip with one line saying what is missing; under CI (CI set)
they fail instead, since `sh dev.sh setup` installs it there.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

SYSTEM_PYTHON = "/usr/bin/python3"
HERE = Path(__file__).parent / "ros1"
TOOLS = ("roscore", "rosbag", "rostopic")


def missing_ros1() -> str | None:
    """What of ROS 1 is missing here, or None."""
    lacking = [t for t in TOOLS if shutil.which(t) is None]
    if lacking:
        return f"no {', '.join(lacking)} on PATH"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import rosbag, rospy, tf2_msgs.msg, "
                            "trajectory_msgs.msg"], capture_output=True, text=True, check=False)
    if probe.returncode:
        return f"{SYSTEM_PYTHON} cannot import rosbag/rospy/messages"
    return None


def require_ros1(*extra_tools: str) -> None:
    """Skip (fail under CI) unless ROS 1 and ``extra_tools`` are here."""
    why = missing_ros1()
    lacking = [t for t in extra_tools if shutil.which(t) is None]
    if why is None and lacking:
        why = f"no {', '.join(lacking)} on PATH"
    if why is None:
        return
    line = (f"real ROS 1 not installed ({why}): run 'sh dev.sh setup' as root, which "
            "installs Debian's ros-core, python3-rosbag, python3-rospy, "
            "ros-robot-state-publisher, rviz, xvfb and imagemagick")
    if os.environ.get("CI"):
        pytest.fail(line)
    pytest.skip(line)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ros_env(home: Path, port: int | None = None, **extra: str) -> dict[str, str]:
    """A ROS 1 environment on loopback that logs into ``home``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS")}
    env.update(ROS_HOME=str(home), ROS_LOG_DIR=str(home / "log"), ROS_IP="127.0.0.1",
               ROS_HOSTNAME="127.0.0.1", PYTHONNOUSERSITE="1")
    env.pop("PYTHONPATH", None)
    env.pop("VIRTUAL_ENV", None)
    env["PATH"] = ":".join(p for p in env.get("PATH", "").split(":") if ".venv" not in p)
    if port is not None:
        env["ROS_MASTER_URI"] = f"http://127.0.0.1:{port}"
    env.update(extra)
    return env


def run_system_python(script: str, *args: str, env: dict[str, str],
                      timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([SYSTEM_PYTHON, str(HERE / script), *args], env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


@contextlib.contextmanager
def roscore(home: Path) -> Iterator[dict[str, str]]:
    """A roscore on a free loopback port; yields the environment that reaches it."""
    port = free_port()
    env = ros_env(home, port)
    proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            probe = subprocess.run(["rosparam", "get", "/run_id"], env=env,
                                   capture_output=True, text=True, check=False)
            if probe.returncode == 0:
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("roscore did not come up")
            time.sleep(0.3)
        yield env
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, 15)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()
