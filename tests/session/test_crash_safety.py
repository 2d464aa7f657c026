"""A process killed at any rename leaves the previous artifact loadable, or the new one.

Each case runs the writer in a child process whose ``os.replace`` and folder swap
(:func:`hgcli.atomic.exchange`) end the process with ``os._exit`` just before, or just
after, their k-th call, for every k until the writer finishes: a kill at each rename, as a
CI timeout or the OOM killer would deliver it. Then the session is read back.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from hgcli.session.artifacts import load_trajectory
from hgcli.session.lock import session_lock
from hgcli.session.store import load_session, save_session
from tests.io.scenario import make_session, make_trajectory
from tests.session.factory import tiny_session

KILLER = textwrap.dedent("""
    import os, sys
    import hgcli.atomic as atomic

    k, when = int(sys.argv[1]), sys.argv[2]
    calls = [0]

    def killing(real):
        def wrapped(*args, **kwargs):
            calls[0] += 1
            if calls[0] == k and when == "before":
                os._exit(137)
            out = real(*args, **kwargs)
            if calls[0] == k and when == "after":
                os._exit(137)
            return out
        return wrapped

    os.replace = killing(os.replace)
    atomic.exchange = killing(atomic.exchange)
""")


def _kill_at_every_rename(body: str, check: object, tmp_path: Path) -> int:
    """Run ``body`` killed before and after each rename; ``check()`` after each. Returns
    how many renames the writer makes."""
    script = tmp_path / "writer.py"
    script.write_text(KILLER + textwrap.dedent(body))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    k = 0
    while True:
        k += 1
        codes = []
        for when in ("before", "after"):
            res = subprocess.run([sys.executable, str(script), str(k), when], env=env,
                                 capture_output=True, text=True, timeout=300, check=False)
            assert res.returncode in (0, 137), res.stderr
            codes.append(res.returncode)
            check()  # type: ignore[operator]
        if codes == [0, 0]:
            return k - 1
        assert k < 20


def test_a_new_trajectory_never_destroys_the_previous_one(tmp_path: Path) -> None:
    s = make_session(tmp_path, "s", duration_s=1.0)
    old = load_trajectory(s).position.copy()
    new = make_trajectory(duration_s=1.0, scale=2.0).position

    def check() -> None:
        got = load_trajectory(s).position
        assert np.array_equal(got, old) or np.array_equal(got, new)

    renames = _kill_at_every_rename(f"""
        from tests.io.scenario import make_trajectory
        from hgcli.session.artifacts import save_trajectory
        save_trajectory({str(s)!r}, make_trajectory(duration_s=1.0, scale=2.0))
    """, check, tmp_path)
    assert renames >= 2
    assert np.array_equal(load_trajectory(s).position, new)
    assert len(list(s.glob("trajectory*.npz"))) == 1  # the old arrays are gone


def test_ingest_force_always_leaves_a_session(tmp_path: Path) -> None:
    out = save_session(tiny_session(n=8, seed=1), tmp_path / "s")

    def check() -> None:
        with session_lock(out):  # recovers what a killed writer left
            pass
        assert len(load_session(out).hands) in (8, 12)
        assert not list(tmp_path.glob(".s.*.tmp")) and not list(tmp_path.glob(".s.old-*"))

    renames = _kill_at_every_rename(f"""
        from tests.session.factory import tiny_session
        from hgcli.session.store import save_session
        save_session(tiny_session(n=12, seed=2), {str(out)!r}, overwrite=True)
    """, check, tmp_path)
    assert renames >= 1
    assert len(load_session(out).hands) == 12


def test_a_rosbag2_re_export_keeps_the_old_bag_until_the_new_one_is_in_place(
        tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader

    from hgcli.io.export import export_session

    s = make_session(tmp_path, "s", duration_s=0.5)
    bag = export_session(s, ["rosbag2"]).results[0].path

    def check() -> None:
        with Reader(bag) as reader:
            assert reader.message_count > 0

    renames = _kill_at_every_rename(f"""
        from hgcli.io.export import export_session
        export_session({str(s)!r}, ["rosbag2"])
    """, check, tmp_path)
    assert renames >= 1


def test_stale_temporaries_are_cleaned_by_the_next_writer(tmp_path: Path) -> None:
    s = make_session(tmp_path, "s", duration_s=0.5)
    leftovers = [s / ".trajectory.toml.abc123.tmp", s / "exports" / ".s.mcap.x1.tmp",
                 tmp_path / ".s.q9.tmp"]
    for p in leftovers:
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.name.endswith("q9.tmp"):
            p.mkdir()
            (p / "spatial_mesh.ply").write_bytes(b"x" * 1000)
        else:
            p.write_bytes(b"half")
    with session_lock(s):
        pass
    assert not any(p.exists() for p in leftovers)
    assert load_session(s) is not None


# ---- children die with their parent ---------------------------------------------------------
def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _kill_run_and_wait(args: list[str], started: int) -> list[int]:
    """Start ``hgcli run ARGS``, wait for ``started`` children, SIGKILL it: the PIDs of
    every child it had (workers, manager, resource tracker) still alive 10 s later."""
    proc = subprocess.Popen([sys.executable, "-m", "hgcli", "run", *args, "--json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    children: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None:
        children = _children(proc.pid)
        if len(children) >= started:  # the processes are up (spawned, then busy)
            break
        time.sleep(0.05)
    assert proc.poll() is None and len(children) >= started, "run never started them"
    time.sleep(1.0)
    children = sorted(set(children) | set(_children(proc.pid)))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    return [p for p in children if _alive(p)]


@pytest.mark.skipif(not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2,
                    reason="reads /proc; needs two cores for the export workers")
def test_sigkill_of_run_leaves_no_export_worker(tmp_path: Path) -> None:
    from hgcli.sim import simulate
    from hgcli.sim.config import SimulateConfig

    sim = simulate(SimulateConfig(duration_s=0.0, seed_rng=3), tmp_path / "cell")
    # One input alone on a machine of two or more cores: its export formats run in
    # worker processes beside the replay.
    assert _kill_run_and_wait([str(sim)], 2) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_a_parallel_run_leaves_no_manager_or_worker(tmp_path: Path) -> None:
    from hgcli.sim import simulate
    from hgcli.sim.config import SimulateConfig

    a = simulate(SimulateConfig(duration_s=0.0, seed_rng=3), tmp_path / "a" / "cell")
    b = simulate(SimulateConfig(duration_s=0.0, seed_rng=4), tmp_path / "b" / "cell")
    # -j 2 runs the inputs in a pool of two, with a multiprocessing manager's server
    # process carrying the progress queue: four children with the resource tracker.
    assert _kill_run_and_wait([str(a), str(b), "-j", "2"], 4) == []
