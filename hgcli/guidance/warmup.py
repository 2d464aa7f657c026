"""Compile every guidance kernel once, ahead of the first command that needs it.

numba compiles a kernel the first time it is called with new argument types, and caches
the result on disk (:mod:`hgcli.guidance._jit`). Cold, that is tens of seconds inside the
first ``guide`` (joint mode, end-effector drag, the collision check and the real-time
loop each add their own kernels and argument types). :func:`warm` runs the real drivers
(``guide_session`` and ``run_realtime``) on a small simulated session, so exactly the
kernels and types a session needs are compiled, and records in a marker file beside the
cache which of numba's cache index files (``*.nbi``) each group produced.

:func:`cold_groups` answers "must this compile?" from that marker without importing
numba: the groups are warm when the marker was written for this hgcli, numba and Python,
every kernel module's source is unchanged (size and mtime, as numba's own index checks)
and every index file it lists is still there.
"""

from __future__ import annotations

import json
import platform
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib import import_module, metadata
from pathlib import Path
from typing import Any, Literal

from hgcli import __version__
from hgcli.errors import GuidanceError
from hgcli.guidance._jit import HERE, kernel_cache_dir

Group = Literal["joint", "ee", "collision", "realtime"]
GROUPS: tuple[Group, ...] = ("joint", "ee", "collision", "realtime")
# The modules that hold @jit kernels (tests/guidance/test_warmup.py checks the list).
KERNEL_MODULES = ("filters", "kinematics", "decomposition", "speed", "solver", "engagement",
                  "zones", "ee_kernels", "collision_kernels", "lead")
MARKER = "hgcli-warm.json"
# Cold compile seconds per group on the project's 2-core machine (docs/benchmarks.md),
# for the one line that says a command must compile; the marker's own figures win.
ESTIMATE_S: dict[Group, float] = {"joint": 20.0, "ee": 35.0, "collision": 15.0,
                                  "realtime": 10.0}
# Steps (guide runs) per group, each one unit of the progress bar.
STEPS: dict[Group, int] = {"joint": 1, "ee": 1, "collision": 2, "realtime": 2}
ProgressFn = Callable[[str, int, int], None]  # (step, steps done, steps in all)


def marker_path() -> Path:
    return kernel_cache_dir() / MARKER


def _key() -> dict[str, str]:
    try:
        numba_version = metadata.version("numba")
    except metadata.PackageNotFoundError:
        numba_version = ""
    return {"hgcli": __version__, "numba": numba_version,
            "python": platform.python_version(), "machine": platform.machine()}


def _sources() -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for name in KERNEL_MODULES:
        st = (HERE / f"{name}.py").stat()
        out[name] = [st.st_size, st.st_mtime_ns]
    return out


def _read_marker() -> dict[str, Any]:
    try:
        doc = json.loads(marker_path().read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def cold_groups(groups: Iterable[Group] = GROUPS) -> list[Group]:
    """The groups among ``groups`` whose kernels are not all compiled and cached (a few
    file reads and stats; numba is not imported)."""
    wanted = list(dict.fromkeys(groups))
    doc = _read_marker()
    if doc.get("key") != _key() or doc.get("sources") != _sources():
        return wanted
    done = doc.get("groups", {})
    cold: list[Group] = []
    for g in wanted:
        entry = done.get(g)
        if not isinstance(entry, dict) or not all(Path(p).is_file()
                                                  for p in entry.get("index", [])):
            cold.append(g)
    return cold


def estimate_s(groups: Iterable[Group]) -> float:
    """Rough cold compile time of ``groups`` (s), for telling the user what to expect."""
    seen = _read_marker().get("groups", {})
    total = 0.0
    for g in groups:
        entry = seen.get(g)
        if isinstance(entry, dict) and isinstance(entry.get("seconds"), (int, float)):
            total += float(entry["seconds"])
        else:
            total += ESTIMATE_S[g]
    return total


def groups_for(mode: str, collision: bool, realtime: bool) -> list[Group]:
    """The kernel groups a guide run with these settings compiles."""
    out: list[Group] = ["joint"]
    if mode != "joint":
        out.append("ee")
    if collision:
        out.append("collision")
    if realtime:
        out.append("realtime")
    return out


def _index_files() -> list[str]:
    """numba's index file of every kernel compiled (or loaded from the cache) so far."""
    out: list[str] = []
    for name in KERNEL_MODULES:
        module = import_module(f"hgcli.guidance.{name}")
        for value in vars(module).values():
            cache = getattr(value, "_cache", None)
            index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
            if index and getattr(value, "signatures", None):
                out.append(str(index))
    return sorted(set(out))


@dataclass(frozen=True)
class WarmReport:
    """What :func:`warm` did: the groups it ran, seconds per group, where the cache is."""

    groups: tuple[Group, ...]
    seconds: dict[str, float]
    cache_dir: Path

    def to_dict(self) -> dict[str, Any]:
        return {"groups": list(self.groups), "seconds": self.seconds,
                "cache_dir": str(self.cache_dir), "marker": str(self.cache_dir / MARKER)}


def _steps(session: Path, b2w: Any) -> dict[Group, list[tuple[str, Callable[[], object]]]]:
    from hgcli.config import config_to_dict, replace_checked
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.pipeline import guide_session
    from hgcli.guidance.realtime import RealtimeOptions, run_realtime

    base = GuideConfig()
    nested = config_to_dict(base)

    def cfg(mode: str, collision: bool) -> GuideConfig:
        return replace_checked(base, "guide", mode=mode,
                               collision={**nested["collision"], "enabled": collision})

    def offline(mode: str, collision: bool) -> Callable[[], object]:
        return lambda: guide_session(session, cfg(mode, collision), base2world=b2w)

    def live(mode: str, collision: bool) -> Callable[[], object]:
        opts = RealtimeOptions(speed=100.0, settle_s=0.5)
        return lambda: run_realtime(session, cfg(mode, collision), opts, base2world=b2w)

    return {
        "joint": [("joint decomposition", offline("joint", False))],
        "ee": [("end-effector drag", offline("ee", False))],
        "collision": [("collision check, joint", offline("joint", True)),
                      ("collision check, end effector", offline("ee", True))],
        "realtime": [("real time, joint", live("joint", False)),
                     ("real time, end effector + collision", live("ee", True))],
    }


def warm(groups: Iterable[Group] = GROUPS, *, progress: ProgressFn | None = None,
         force: bool = False) -> WarmReport:
    """Compile the kernels of ``groups`` (only the cold ones unless ``force``) by guiding a
    small simulated session with each; record them in the marker file."""
    todo = list(dict.fromkeys(groups)) if force else cold_groups(groups)
    cache = kernel_cache_dir()
    if not todo:
        return WarmReport((), {}, cache)
    from hgcli.session.artifacts import load_ground_truth
    from hgcli.sim import SimulateConfig, simulate

    total = 1 + sum(STEPS[g] for g in todo)
    seconds: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="hgcli-warmup-") as tmp:
        session = Path(tmp) / "drag"
        if progress:
            progress("a small simulated session", 0, total)
        simulate(SimulateConfig(scenario="drag-tool", seed_rng=7), session,
                 created_by="hgcli warmup")
        truth = load_ground_truth(session)
        if truth is None:  # simulate always writes it
            raise GuidanceError(f"{session}: the warm-up session has no ground truth")
        steps = _steps(session, truth.robot_base2world)
        done = 1
        for g in todo:
            t0 = time.perf_counter()
            for label, fn in steps[g]:
                if progress:
                    progress(label, done, total)
                fn()
                done += 1
            seconds[g] = time.perf_counter() - t0
            _record(g, seconds[g])
        if progress:
            progress("done", done, total)
    return WarmReport(tuple(todo), seconds, cache)


def fill_robot_cache() -> list[str]:
    """Compile each built-in robot into the robot cache (:mod:`hgcli.robot.cache`), with
    the link spheres and their hierarchy at the default collision settings, so that a
    first guide needs neither yourdfpy nor trimesh. Returns the robots' names."""
    from hgcli.guidance.collision import CollisionChecker
    from hgcli.guidance.config import CollisionConfig
    from hgcli.robot import BUILTIN_ROBOTS, load_robot

    for name in BUILTIN_ROBOTS:
        CollisionChecker(load_robot(name), CollisionConfig())
    return list(BUILTIN_ROBOTS)


def _record(group: Group, seconds: float) -> None:
    """Add ``group`` to the marker (started afresh when hgcli, numba or a source changed)."""
    from hgcli.atomic import write_bytes

    doc = _read_marker()
    if doc.get("key") != _key() or doc.get("sources") != _sources():
        doc = {"key": _key(), "sources": _sources(), "groups": {}}
    doc.setdefault("groups", {})[group] = {"seconds": round(seconds, 2),
                                          "index": _index_files()}
    try:
        write_bytes(marker_path(), json.dumps(doc, indent=1).encode())
    except Exception:  # an unwritable cache only means checking again next time
        return
