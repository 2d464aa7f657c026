"""Kernels compiled once: every kernel module is warmed, "must compile" is detected from
numba's own cache files, and a read-only install caches in the user's cache folder."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import hgcli
from hgcli.guidance import warmup

GUIDANCE = Path(hgcli.__file__).parent / "guidance"


def test_every_module_with_a_kernel_is_warmed() -> None:
    """A kernel module the warm-up does not know would compile silently in a user's run."""
    with_kernels = sorted(p.stem for p in GUIDANCE.glob("*.py")
                          if re.search(r"^@jit\b", p.read_text(), re.MULTILINE))
    assert with_kernels == sorted(warmup.KERNEL_MODULES)
    for group in warmup.GROUPS:
        assert group in warmup.ESTIMATE_S
        assert warmup.STEPS[group] >= 1


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setattr(warmup, "kernel_cache_dir", lambda: tmp_path)
    return tmp_path


def _marker(cache: Path, index: list[str]) -> None:
    doc = {"key": warmup._key(), "sources": warmup._sources(),
           "groups": {"joint": {"seconds": 3.0, "index": index}}}
    (cache / warmup.MARKER).write_text(json.dumps(doc))


def test_cold_until_the_marker_and_its_index_files_exist(cache: Path) -> None:
    assert warmup.cold_groups() == list(warmup.GROUPS)
    index = cache / "solver.guidance_step-139.py311.nbi"
    index.write_bytes(b"")
    _marker(cache, [str(index)])
    assert warmup.cold_groups(["joint", "ee"]) == ["ee"]
    assert warmup.estimate_s(["joint"]) == 3.0  # the marker's own measurement
    index.unlink()  # numba's cache emptied (e.g. by hand): compile again
    assert warmup.cold_groups(["joint"]) == ["joint"]


def test_a_changed_source_or_numba_makes_every_group_cold(cache: Path) -> None:
    _marker(cache, [])
    assert warmup.cold_groups(["joint"]) == []
    doc = json.loads((cache / warmup.MARKER).read_text())
    doc["sources"]["solver"][1] += 1  # solver.py saved again
    (cache / warmup.MARKER).write_text(json.dumps(doc))
    assert warmup.cold_groups(["joint"]) == ["joint"]
    _marker(cache, [])
    doc = json.loads((cache / warmup.MARKER).read_text())
    doc["key"]["numba"] = "0.0.1"
    (cache / warmup.MARKER).write_text(json.dumps(doc))
    assert warmup.cold_groups(["joint"]) == ["joint"]


def test_groups_follow_the_guide_settings() -> None:
    assert warmup.groups_for("joint", False, False) == ["joint"]
    assert warmup.groups_for("ee", True, True) == ["joint", "ee", "collision", "realtime"]


def test_a_read_only_install_caches_in_the_user_cache_folder(tmp_path: Path) -> None:
    """The package copied into a read-only folder (for root, whom permission bits do not
    stop: a read-only bind mount in a private mount namespace): a kernel still compiles
    and its cache lands under XDG_CACHE_HOME, not in the copy."""
    ro = tmp_path / "site"
    shutil.copytree(GUIDANCE.parent, ro / "hgcli",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    home = tmp_path / "home"
    home.mkdir()
    code = ("from hgcli.guidance import filters\n"
            "from hgcli.guidance._jit import kernel_cache_dir\n"
            "print(filters.smoothing_alpha(1.0, 0.01))\n"
            "print(kernel_cache_dir())\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(ro), HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
    cmd = [sys.executable, "-c", code]
    if os.geteuid() == 0:
        if shutil.which("unshare") is None:
            pytest.skip("root without unshare cannot make a read-only folder")
        cmd = ["unshare", "-m", "sh", "-c", 'mount --bind -o ro "$0" "$0" && exec "$@"',
               str(ro), *cmd]
    else:
        for q in [ro, *ro.rglob("*")]:
            q.chmod(0o555 if q.is_dir() else 0o444)
    try:
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300,
                             cwd=home, check=False)
    finally:
        for q in [ro, *ro.rglob("*")]:
            q.chmod(0o755 if q.is_dir() else 0o644)
    if "mount" in out.stderr and out.returncode != 0:
        pytest.skip(f"no read-only bind mount here: {out.stderr.strip()}")
    assert out.returncode == 0, out.stderr
    value, cache_dir = out.stdout.split()
    assert abs(float(value) - 1 / (1 + 1 / (2 * math.pi * 0.01))) < 1e-12
    assert Path(cache_dir).is_relative_to(home / ".cache" / "hgcli" / "numba")
    assert list(Path(cache_dir).glob("filters.smoothing_alpha-*.nbi"))
    assert not list(ro.rglob("*.nbi"))


def test_warmup_fills_the_robot_cache_so_a_collision_set_up_needs_no_mesh_library(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """After the warm-up's robot step, a process that loads the robot and builds its
    collision checker imports neither yourdfpy, trimesh nor scipy's spatial or cluster
    modules, and writes nothing new into the cache."""
    from hgcli.robot.description import _load_cached

    xdg = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(xdg))
    monkeypatch.delenv("HGCLI_ROBOT_CACHE", raising=False)
    _load_cached.cache_clear()
    try:
        assert warmup.fill_robot_cache() == ["kr5_arc"]
    finally:
        _load_cached.cache_clear()
    files = sorted(p.name for p in (xdg / "hgcli" / "robots").iterdir())
    assert len(files) == 3   # the robot, its link spheres, their hierarchy
    code = ("import sys\nfrom hgcli.guidance.collision import CollisionChecker\n"
            "from hgcli.guidance.config import CollisionConfig\n"
            "from hgcli.robot import load_robot\n"
            "c = CollisionChecker(load_robot('kr5_arc'), CollisionConfig())\n"
            "print(len(c.spheres.radii), *(m in sys.modules for m in "
            "('yourdfpy', 'trimesh', 'scipy.spatial', 'scipy.cluster')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "XDG_CACHE_HOME": str(xdg)}, check=True,
                         timeout=300)
    count, *imported = out.stdout.split()
    assert int(count) > 1000 and imported == ["False"] * 4
    assert sorted(p.name for p in (xdg / "hgcli" / "robots").iterdir()) == files
