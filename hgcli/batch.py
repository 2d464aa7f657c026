"""``hgcli run``: the whole pipeline over one or many sessions, in parallel, with a report.

Per input: ingest (when it is a raw recording), register, guide, export (every format),
replay. Each stage's result and timing go into a JSON-ready report; quality gates
(registration RMS, tracking error against ground truth, the export's limit check) decide
whether the session passed. Inputs run in worker processes (``jobs``, a
``ProcessPoolExecutor``) or on an existing Dask cluster (``scheduler``); one failing input
never stops the others. Workers receive and return plain data (paths, dicts), so the same
function runs locally and on remote workers that see the same shared storage.
"""

from __future__ import annotations

import os
import shutil
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from hgcli.errors import ConfigError, HgcliError

STAGES = ("ingest", "register", "guide", "export", "replay")
ProgressFn = Callable[[str, str, str], None]  # (input name, stage, state)


@dataclass(frozen=True)
class RunConfig:
    """The ``[run]`` section: what runs and the quality gates (docs/outputs.md).

    A session fails when its registration RMS exceeds ``max_rms_m``, when it has ground
    truth and the guided point's 95th-percentile distance from the true path exceeds
    ``max_tracking_error_m``, or when the trajectory breaks a limit on a ``rate_check``
    controller (the export refuses it).
    """

    formats: tuple[str, ...] = ("mcap", "rosbag2", "rosbag1")
    replay: bool = True
    rate_check: str = "4ms"
    storage: str = "mcap"
    max_rms_m: float = 0.01
    max_tracking_error_m: float = 0.05
    require_registration_ok: bool = True
    base_pose: tuple[float, ...] = ()      # x, y, z (m), yaw (deg): guide from this pose

    def validate(self) -> None:
        from hgcli.io.export import CYCLES_S, FORMATS

        bad = [f for f in self.formats if f not in FORMATS]
        if bad:
            raise ConfigError(f"[run] formats: {bad[0]!r} is not one of {', '.join(FORMATS)}")
        if self.rate_check not in CYCLES_S:
            raise ConfigError(f"[run] rate_check: must be 4ms or 12ms, got {self.rate_check!r}")
        if self.storage not in ("sqlite3", "mcap"):
            raise ConfigError(f"[run] storage: must be sqlite3 or mcap, got {self.storage!r}")
        if len(self.base_pose) not in (0, 4):
            raise ConfigError("[run] base_pose: x, y, z (m) and yaw (degrees), 4 numbers, "
                              f"got {len(self.base_pose)}")
        for name in ("max_rms_m", "max_tracking_error_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"[run] {name}: must be greater than 0")


@dataclass(frozen=True)
class RunOptions:
    """Everything a worker needs, picklable: the config file, the run config, the output
    folder (None: work in place), whether to replace a previous result there (never by
    default: a run deletes nothing it did not make), how many processes one input may use
    (export formats and the replay side by side), the exports' start time (None: each
    session's own clock origin, else now), whether to wait for a session another process
    holds, and each input's folder name in ``out_dir`` (unique per batch)."""

    config_path: str | None
    run: RunConfig
    out_dir: str | None = None
    overwrite: bool = False
    workers: int = 1
    start_ns: int | None = None
    wait: bool = False                              # for a session another process writes
    out_names: tuple[tuple[str, str], ...] = ()     # input -> its folder in out_dir


@dataclass
class StageResult:
    """One stage of one input: ``ok``, seconds, a JSON-ready result or the error line."""

    ok: bool
    seconds: float
    result: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    skipped: bool = False


def _classify(item: Path) -> str:
    if (item / "session.toml").is_file():
        return "session"
    if item.exists():
        return "recording"
    return "missing"


def _stage(name: str, fn: Callable[[], dict[str, Any]], stages: dict[str, Any],
           progress: ProgressFn | None, label: str) -> bool:
    if progress:
        progress(label, name, "running")
    t0 = time.perf_counter()
    try:
        result = fn()
        stages[name] = asdict(StageResult(True, time.perf_counter() - t0, result))
        ok = True
    except HgcliError as err:
        stages[name] = asdict(StageResult(False, time.perf_counter() - t0, error=str(err)))
        ok = False
    except ImportError as err:
        stages[name] = asdict(StageResult(
            False, time.perf_counter() - t0,
            error=f"the {name} stage is not available in this installation ({err})"))
        ok = False
    except Exception as err:  # one input's bug must not stop the batch: report it
        stages[name] = asdict(StageResult(
            False, time.perf_counter() - t0,
            error=f"internal error: {type(err).__name__}: {err}",
            result={"traceback": traceback.format_exc(limit=8)}))
        ok = False
    if progress:
        progress(label, name, "done" if ok else "failed")
    return ok


def _gate(name: str, value: float | None, limit: float, ok: bool | None = None) -> dict[str, Any]:
    passed = ok if ok is not None else (value is not None and value <= limit)
    return {"name": name, "value": value, "limit": limit, "ok": bool(passed)}


def run_one(item: str, options: RunOptions, progress: ProgressFn | None = None
            ) -> dict[str, Any]:
    """Run the pipeline on one session folder or raw recording; never raises.

    Returns the report of this input: its stages (each ``ok``, ``seconds``, ``result`` or
    ``error``), its gates and whether it passed. The session it writes is locked from
    before its first write to the end (:mod:`hgcli.session.lock`).
    """
    import contextlib

    with contextlib.ExitStack() as held:
        return _run_one(item, options, progress, held)


def _locked(session_dir: Path, options: RunOptions, held: Any, stages: dict[str, Any]
            ) -> bool:
    """Take the session's lock into ``held``; False (an ingest error) when it is in use."""
    from hgcli.session.lock import session_lock

    try:
        held.enter_context(session_lock(session_dir, wait=options.wait))
    except HgcliError as err:
        stages["ingest"] = asdict(StageResult(False, 0.0, error=str(err)))
        return False
    return True


def _run_one(item: str, options: RunOptions, progress: ProgressFn | None, held: Any
             ) -> dict[str, Any]:
    from hgcli.config import load_config_file, section_from_mapping

    t_start = time.perf_counter()
    src = Path(item)
    label = src.name or str(src)
    report: dict[str, Any] = {"input": str(src), "name": label, "stages": {}, "gates": [],
                              "ok": False}
    stages: dict[str, Any] = report["stages"]
    cfg = options.run
    try:
        sections = load_config_file(options.config_path)
    except HgcliError as err:
        stages["config"] = asdict(StageResult(False, 0.0, error=str(err)))
        return _finish(report, t_start, cfg)
    kind = _classify(src)
    session_dir = src
    if kind == "missing":
        stages["ingest"] = asdict(StageResult(False, 0.0, error=f"{src}: no such file or "
                                              "folder"))
        return _finish(report, t_start, cfg)
    if kind == "recording":
        if options.out_dir is None:
            stages["ingest"] = asdict(StageResult(
                False, 0.0, error=f"{src}: a raw recording needs --out DIR for its session"))
            return _finish(report, t_start, cfg)
        session_dir = Path(options.out_dir) / dict(options.out_names).get(
            item, src.stem if src.is_file() else src.name)
        if not _locked(session_dir, options, held, stages):
            return _finish(report, t_start, cfg)

        def do_ingest() -> dict[str, Any]:
            from hgcli.session.ingest import ingest
            from hgcli.session.ingest_config import IngestConfig

            icfg = section_from_mapping(IngestConfig, sections.get("ingest", {}), "ingest")
            files = sorted(p for p in src.iterdir() if p.is_file()) if src.is_dir() else [src]
            res = ingest(files, icfg, session_dir, overwrite=options.overwrite,
                         created_by="hgcli run")
            return dict(res.summary)

        if not _stage("ingest", do_ingest, stages, progress, label):
            return _finish(report, t_start, cfg)
    else:
        stages["ingest"] = asdict(StageResult(True, 0.0, {"session": str(src)}, skipped=True))
        if progress:
            progress(label, "ingest", "done")
        if options.out_dir is not None:
            session_dir = Path(options.out_dir) / dict(options.out_names).get(item, src.name)
        if not _locked(session_dir, options, held, stages):
            return _finish(report, t_start, cfg)
        if session_dir.resolve() != src.resolve():
            from hgcli.atomic import atomic_dir

            try:
                # Copied whole or not at all, over an old copy only when asked; links are
                # copied as links, so a link out of the session stays one (and is refused).
                with atomic_dir(session_dir, overwrite=options.overwrite) as tmp:
                    shutil.copytree(src, tmp, symlinks=True, dirs_exist_ok=True)
            except (OSError, HgcliError) as err:
                reason = err.strerror if isinstance(err, OSError) else str(err)
                stages["ingest"] = asdict(StageResult(
                    False, 0.0, error=f"cannot copy {src} to {session_dir}: {reason or err}"))
                return _finish(report, t_start, cfg)
    report["session"] = str(session_dir)

    def do_register() -> dict[str, Any]:
        from hgcli.registration import register_session
        from hgcli.registration.config import RegisterConfig
        from hgcli.session.artifacts import save_registration

        rcfg = section_from_mapping(RegisterConfig, sections.get("register", {}), "register")
        reg = register_session(session_dir, rcfg)
        save_registration(session_dir, reg)
        out = reg.to_dict()
        out.pop("config", None)
        return out

    def do_guide() -> dict[str, Any]:
        from hgcli.guidance import guide_session
        from hgcli.guidance.config import GuideConfig
        from hgcli.session.artifacts import save_trajectory

        gcfg = section_from_mapping(GuideConfig, sections.get("guide", {}), "guide")
        base = None
        if cfg.base_pose:
            import math

            from hgcli.frames import xyz_yaw_to_transform

            x, y, z, yaw = cfg.base_pose
            base = xyz_yaw_to_transform(x, y, z, math.radians(yaw))
        traj = guide_session(session_dir, gcfg, base2world=base)
        save_trajectory(session_dir, traj)
        return {"samples": len(traj.t_ns), "rate_hz": traj.rate_hz,
                "events": len(traj.events), "summary": traj.summary}

    def export_options() -> dict[str, Any]:
        from hgcli.io.config import ExportConfig
        from hgcli.io.export import CYCLES_S

        ecfg = section_from_mapping(ExportConfig, sections.get("export", {}), "export")
        return {"cycle_s": CYCLES_S[cfg.rate_check], "cfg": ecfg, "storage": cfg.storage,
                "start_ns": options.start_ns}

    def do_export() -> dict[str, Any]:
        from hgcli.io.export import export_session

        rep = export_session(session_dir, list(cfg.formats),  # type: ignore[arg-type]
                             **export_options())
        return rep.to_dict()

    def do_replay() -> dict[str, Any]:
        from hgcli.io.config import ReplayConfig
        from hgcli.io.rerun_replay import replay_session

        pcfg = section_from_mapping(ReplayConfig, sections.get("replay", {}), "replay")
        return replay_session(session_dir, cfg=pcfg, require_trajectory=True).to_dict()

    for name, fn in (("register", do_register), ("guide", do_guide)):
        ok = _stage(name, fn, stages, progress, label)
        if ok and name == "register" and not stages[name]["result"].get("success", True):
            # a pose the registration rejected must not guide: the stage failed
            reasons = "; ".join(str(r) for r in stages[name]["result"].get("verdict", {})
                                .get("reasons", [])) or "no reason given"
            stages[name]["ok"] = False
            stages[name]["error"] = (f"the registration failed ({reasons}); pass "
                                     "--base-pose to guide from a known pose")
            ok = bool(cfg.base_pose)
        if not ok:
            _skip_after(name, stages, cfg)
            return _finish(report, t_start, cfg)
    if options.workers > 1 and (cfg.replay or len(cfg.formats) > 1):
        _export_and_replay_side_by_side(session_dir, cfg, options.workers, export_options(),
                                        do_replay, stages, progress, label)
    else:
        _stage("export", do_export, stages, progress, label)
        if cfg.replay:
            _stage("replay", do_replay, stages, progress, label)
    return _finish(report, t_start, cfg)


def _export_and_replay_side_by_side(session_dir: Path, cfg: RunConfig, workers: int,
                                    export_options: dict[str, Any],
                                    do_replay: Callable[[], dict[str, Any]],
                                    stages: dict[str, Any], progress: ProgressFn | None,
                                    label: str) -> None:
    """Each export format in its own process while this process logs the replay."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from hgcli.io.export import combine_reports, submit_exports

    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        futures = submit_exports(pool, session_dir, list(cfg.formats),  # type: ignore[arg-type]
                                 **export_options)
        if progress:
            progress(label, "export", "running")
        if cfg.replay:
            _stage("replay", do_replay, stages, progress, label)

        def collect() -> dict[str, Any]:
            reports = [f.result() for f in futures]
            return combine_reports(reports, time.perf_counter() - t0).to_dict()

        _stage("export", collect, stages, None, label)
        stages["export"]["seconds"] = time.perf_counter() - t0
        if progress:
            progress(label, "export", "done" if stages["export"]["ok"] else "failed")


def die_with_parent(parent_pid: int) -> None:
    """Worker (and manager) initializer: the kernel kills this process when its parent dies.

    A killed ``hgcli run`` (SIGKILL, a CI timeout) cannot tear its pool down, and its
    workers used to go on writing exports into the session, then hang. Linux's
    ``PR_SET_PDEATHSIG`` ends them with the parent; a parent already gone ends them now."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown must do
        return
    if os.getppid() != parent_pid:
        os._exit(1)


def _skip_after(failed: str, stages: dict[str, Any], cfg: RunConfig) -> None:
    """The stages after ``failed`` did not run: listed as skipped, so reports keep them."""
    later = STAGES[STAGES.index(failed) + 1:]
    for name in later:
        if name == "replay" and not cfg.replay:
            continue
        stages.setdefault(name, asdict(StageResult(
            False, 0.0, error=f"not run: the {failed} stage failed", skipped=True)))


def _finish(report: dict[str, Any], t_start: float, run: RunConfig) -> dict[str, Any]:
    """Gates from the stages' results; ``ok`` when every stage ran and every gate passed."""
    cfg_gates: list[dict[str, Any]] = []
    stages = report["stages"]
    reg = stages.get("register", {})
    if reg.get("ok"):
        metrics = reg["result"].get("metrics", {})
        cfg_gates.append(_gate("registration_rms_m", metrics.get("rms_m"),
                               run.max_rms_m))
        if run.require_registration_ok:
            cfg_gates.append(_gate("registration_ok", None, 1.0,
                                   bool(reg["result"].get("success"))))
    guide = stages.get("guide", {})
    if guide.get("ok"):
        fid = guide["result"].get("summary", {}).get("fidelity", {})
        if "p95_m" in fid:
            cfg_gates.append(_gate("tracking_error_p95_m", float(fid["p95_m"]),
                                   run.max_tracking_error_m))
    export = stages.get("export", {})
    if export.get("ok"):
        safety = export["result"]["safety"]
        cfg_gates.append(_gate("limit_violations", float(len(safety["violations"])), 0.0,
                               bool(safety["ok"])))
    elif "export" in stages and "breaks the robot's limits" in str(export.get("error")):
        cfg_gates.append(_gate("limit_violations", None, 0.0, False))
    report["gates"] = cfg_gates
    ran = [s for s in stages.values() if not s.get("skipped")]
    report["ok"] = bool(ran) and all(s["ok"] for s in stages.values()) and all(
        g["ok"] for g in cfg_gates) and "export" in stages
    report["seconds"] = time.perf_counter() - t_start
    return report


class _QueueProgress:
    """Progress updates from a worker process, through a manager queue (picklable)."""

    def __init__(self, queue: Any) -> None:
        self.queue = queue

    def __call__(self, name: str, stage: str, state: str) -> None:
        self.queue.put((name, stage, state))


def run_batch(items: Sequence[str], options: RunOptions, *, jobs: int = 1,
              scheduler: str | None = None, progress: ProgressFn | None = None
              ) -> dict[str, Any]:
    """Run every input; returns the batch report (``ok`` only when every input passed)."""
    t0 = time.perf_counter()
    items = [str(Path(i).resolve()) for i in items]
    if options.out_dir is not None:
        out = Path(options.out_dir).resolve()
        options = replace(options, out_dir=str(out), out_names=output_names(items))
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise HgcliError(f"cannot create {out}: {err.strerror or err}",
                             hint="check that the folder is writable") from None
    if scheduler:
        reports = _run_dask(items, options, scheduler, progress)
        how: dict[str, Any] = {"scheduler": scheduler, "jobs": None}
    elif jobs <= 1 or len(items) == 1:
        reports = [run_one(i, options, progress) for i in items]
        how = {"scheduler": None, "jobs": 1}
    else:
        reports = _run_pool(items, options, jobs, progress)
        how = {"scheduler": None, "jobs": jobs}
    return {"ok": all(r["ok"] for r in reports), "sessions": reports,
            "passed": sum(r["ok"] for r in reports), "failed": sum(not r["ok"] for r in reports),
            "seconds": time.perf_counter() - t0, **how}


def output_names(items: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """A folder name per input, unique in the batch: ``x/cell`` and ``y/cell`` become
    ``cell`` and ``cell-2`` (in input order), so no input's results replace another's."""
    taken: set[str] = set()
    names = []
    for item in items:
        src = Path(item)
        base = src.stem if src.is_file() else src.name
        name, k = base, 1
        while name in taken:
            k += 1
            name = f"{base}-{k}"
        taken.add(name)
        names.append((item, name))
    return tuple(names)


def _run_pool(items: Sequence[str], options: RunOptions, jobs: int,
              progress: ProgressFn | None) -> list[dict[str, Any]]:
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from multiprocessing.managers import SyncManager

    ctx = mp.get_context("spawn")  # fork would copy open3d/numba thread pools
    # The progress queue's server process dies with this one too, like the workers: a
    # killed run would otherwise leave it (and the resource tracker it keeps) running.
    manager = SyncManager(ctx=ctx)
    manager.start(die_with_parent, (os.getpid(),))
    with manager, ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=die_with_parent,
            initargs=(os.getpid(),)) as pool:
        q = manager.Queue()
        sink = _QueueProgress(q) if progress else None
        futures = {pool.submit(run_one, i, options, sink): i for i in items}
        done_reports: dict[str, dict[str, Any]] = {}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            if progress:
                while True:
                    try:
                        progress(*q.get_nowait())
                    except queue_mod.Empty:
                        break
            for fut in finished:
                item = futures[fut]
                try:
                    done_reports[item] = fut.result()
                except Exception as err:  # a worker that died (e.g. out of memory)
                    done_reports[item] = _crashed(item, err)
        return [done_reports[i] for i in items]


def _crashed(item: str, err: BaseException) -> dict[str, Any]:
    return {"input": item, "name": Path(item).name, "ok": False, "gates": [], "seconds": 0.0,
            "stages": {"worker": asdict(StageResult(
                False, 0.0, error=f"the worker failed: {type(err).__name__}: {err}"))}}


def _run_dask(items: Sequence[str], options: RunOptions, scheduler: str,
              progress: ProgressFn | None) -> list[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise HgcliError("--scheduler needs Dask's distributed package",
                         hint="pip install 'hgcli[dask]'") from None
    try:
        client = Client(scheduler, timeout="5s")
    except (OSError, TimeoutError) as err:
        raise HgcliError(f"cannot reach the Dask scheduler at {scheduler}: {err}",
                         hint="check the address (e.g. tcp://host:8786)") from None
    try:
        futures = client.map(run_one, list(items), options=options, pure=False)
        index = {f.key: i for f, i in zip(futures, items, strict=True)}
        done: dict[str, dict[str, Any]] = {}
        for fut in as_completed(futures):
            item = index[fut.key]
            try:
                done[item] = fut.result()
            except Exception as err:
                done[item] = _crashed(item, err)
            if progress:
                progress(Path(item).name, "all", "done" if done[item]["ok"] else "failed")
        return [done[i] for i in items]
    finally:
        client.close()


def example_session() -> Path:
    """The example session that ships in ``sessions/`` (the first, by name)."""
    from hgcli.errors import SessionError

    here = Path(__file__).resolve().parent
    for root in (here / "_sessions", here.parent / "sessions"):
        if root.is_dir():
            found = sorted(p.parent for p in root.glob("*/session.toml"))
            if found:
                return found[0]
    raise SessionError("no example session ships with this installation (sessions/ is "
                       "empty or missing)", hint="make one with 'hgcli simulate'")
