"""One writer per session: a second one waits or is refused, and `run` replaces nothing
it did not make.

Found by running two `hgcli run` on one session (one reported *pass* over the other's
*failed* files) and `hgcli run x/cell y/cell --out runs` (the second deleted the first's
results). The concurrent cases run real `hgcli` processes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hgcli.batch import output_names
from hgcli.cli import app
from hgcli.errors import SessionError
from hgcli.session.lock import holder, session_lock
from tests.io.scenario import make_session

runner = CliRunner()
HGCLI = [sys.executable, "-m", "hgcli"]


@pytest.fixture(scope="module")
def sim_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hgcli.sim import simulate
    from hgcli.sim.config import SimulateConfig

    return simulate(SimulateConfig(duration_s=0.0, seed_rng=3),
                    tmp_path_factory.mktemp("lock") / "cell")


def test_a_second_writer_in_this_process_tree_is_refused_with_the_pid(tmp_path: Path) -> None:
    s = make_session(tmp_path, "s", duration_s=0.5)
    with session_lock(s):
        assert holder(s) == os.getpid()
        with (pytest.raises(SessionError, match=f"in use by PID {os.getpid()}"),
              session_lock(s)):
            pass
        res = subprocess.run([*HGCLI, "export", str(s), "--out", str(tmp_path / "x.mcap")],
                             capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 1
    assert f"the session is in use by PID {os.getpid()}" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()
    with session_lock(s):  # released on leaving the block
        pass


def test_wait_blocks_until_the_holder_is_done(tmp_path: Path) -> None:
    s = make_session(tmp_path, "s", duration_s=0.5)
    out = tmp_path / "x.mcap"
    with session_lock(s):
        proc = subprocess.Popen([*HGCLI, "export", str(s), "--out", str(out), "--wait"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)
        assert proc.poll() is None and not out.exists()  # still waiting
        released = time.monotonic()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.exists() and time.monotonic() > released


def test_a_crashed_holder_leaves_no_lock(tmp_path: Path) -> None:
    s = make_session(tmp_path, "s", duration_s=0.5)
    code = ("import sys, os; from hgcli.session.lock import session_lock\n"
            f"with session_lock({str(s)!r}): os._exit(3)")
    assert subprocess.run([sys.executable, "-c", code], timeout=60, check=False).returncode == 3
    with session_lock(s):
        pass


def test_two_concurrent_runs_the_second_is_refused(sim_session: Path) -> None:
    first = subprocess.Popen([*HGCLI, "run", str(sim_session), "--no-replay", "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while holder(sim_session) != first.pid and time.monotonic() < deadline:
        time.sleep(0.05)
    assert holder(sim_session) == first.pid, "the first run never took the lock"
    second = subprocess.run([*HGCLI, "run", str(sim_session), "--no-replay", "--json"],
                            capture_output=True, text=True, timeout=120, check=False)
    first.communicate(timeout=300)
    assert second.returncode == 1
    assert f"in use by PID {first.pid}" in second.stdout


def test_inputs_of_one_name_get_their_own_folders() -> None:
    names = dict(output_names(["/x/cell", "/y/cell", "/z/cell", "/x/other"]))
    assert names == {"/x/cell": "cell", "/y/cell": "cell-2", "/z/cell": "cell-3",
                     "/x/other": "other"}


def test_run_never_replaces_results_it_did_not_make(sim_session: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "cell").mkdir(parents=True)
    keep = runs / "cell" / "results.txt"
    keep.write_text("someone's results")
    res = runner.invoke(app, ["run", str(sim_session), "--out", str(runs), "--no-replay",
                              "--json"])
    assert res.exit_code == 1
    assert keep.read_text() == "someone's results"
    assert "already exists" in res.output and "--force" in res.output
