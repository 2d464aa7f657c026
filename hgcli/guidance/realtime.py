"""Soft real time (``hgcli guide --realtime``): frames as they arrive, commands on the clock.

Three threads, so that nothing slow ever holds up a controller cycle:

- **command loop** (the caller's thread): wakes at absolute deadlines ``start + k T``
  (T = 4 ms at 250 Hz), takes the newest raw target if one came, asks the watchdog, the
  collision speed scaler and the command generator for the cycle's command, and records it.
  It never waits for a frame: without a new target it keeps following the last one (the
  generator holds it), so a late frame costs nothing but its own lateness. A cycle whose
  command is ready only after its slot ended (``start + (k + 1) T``) is counted late; if
  the loop itself was held up it catches up cycle by cycle (each counted) so the recorded
  trajectory stays continuous.
- **frame worker**: takes frames in order (a paced replay of the session's hands, by their
  time stamps, or lines from stdin / UDP / a file through :mod:`hgcli.guidance.stream`),
  runs the guidance solver (gating, filter, zones, decomposition or end-effector drag),
  cuts the target back at the collision margin, and hands the target over. Its latency,
  **arrival → target handed to the command loop**, is measured per frame, and also
  **arrival → first command computed toward it** (which adds the wait for the next cycle,
  up to T).
- **output worker**: writes batches of commands to the live MCAP file and the rerun
  viewer, so file and network I/O stay off the clock.

The watchdog (the guide stage's) is fed each frame's status with the frame's arrival time
and asked every cycle: a hand stream that stalls while a hand holds a link makes it fire,
the generator brakes to rest, and frames are ignored until then. Python threads share one
interpreter lock; the loop lowers the lock's switch interval (``switch_interval_s``) so a
busy worker hands it over within a fraction of a cycle.
"""

from __future__ import annotations

import contextlib
import gc
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.errors import GuidanceError
from hgcli.robot.model import F64, RobotModel

if TYPE_CHECKING:
    from hgcli.guidance.config import GuideConfig
    from hgcli.session.artifacts import Event, Trajectory

I64 = NDArray[np.int64]
OUTPUT_BATCH = 12          # cycles per batch for the output worker (48 ms at 250 Hz)


@dataclass(frozen=True)
class RealtimeOptions:
    """How ``guide --realtime`` runs.

    ``source``: ``session`` (replay the session's hands paced by their time stamps),
    ``stdin``, ``udp://HOST:PORT`` or a file of lines (a captured stream, replayed paced by
    its time stamps); ``speed``: pace of replays (1 = real time; faster is for tests and is
    reported); ``mcap``: live MCAP path; ``connect``: a
    rerun viewer's gRPC URL; ``duration_s``: stop after this long (0 = when the input
    ends); ``idle_timeout_s``: a stream with no line for this long ends (0 = never, EOF
    ends it); ``settle_s``: after the input ends, keep commanding until at rest, at most
    this long; ``max_rate_hz``: flood limit of a stream.
    """

    source: str = "session"
    speed: float = 1.0
    mcap: Path | None = None
    connect: str | None = None
    duration_s: float = 0.0
    idle_timeout_s: float = 0.0
    settle_s: float = 5.0
    max_rate_hz: float = 240.0
    switch_interval_s: float = 2e-4
    priority: int = 0

    def validate(self) -> None:
        if not 0.01 <= self.speed <= 100.0:
            raise GuidanceError(f"--speed must be 0.01 to 100, got {self.speed}")
        for name in ("duration_s", "idle_timeout_s", "settle_s", "max_rate_hz"):
            value = getattr(self, name)
            if not (value >= 0.0 and np.isfinite(value)):
                raise GuidanceError(f"real-time option {name} must be a finite number >= 0, "
                                    f"got {value}")


@dataclass(frozen=True)
class RealtimeResult:
    """The trajectory (to save in the session) and the real-time report (also in its
    summary under ``realtime``)."""

    trajectory: Trajectory
    report: dict[str, Any]


@dataclass
class _Shared:
    """What the frame worker hands the command loop (reference swaps are atomic)."""

    latest: tuple[int, F64, float, int] | None = None   # seq, target, gain, arrival ns
    statuses: deque[tuple[int, int]] = field(default_factory=deque)  # arrival ns, status
    reset_q: F64 | None = None
    braking: bool = False
    skipped: int = 0          # frames that arrived while the robot braked to rest
    done: bool = False
    error: BaseException | None = None


class _Grow:
    """A growing float64/int64 table (amortised doubling)."""

    def __init__(self, width: int, dtype: type = np.float64) -> None:
        self.data: NDArray[Any] = np.zeros((1024, width), dtype)
        self.n = 0

    def add(self, row: ArrayLike) -> None:
        if self.n == len(self.data):
            self.data = np.concatenate([self.data, np.zeros_like(self.data)])
        self.data[self.n] = row
        self.n += 1

    def view(self) -> NDArray[Any]:
        return self.data[: self.n]


def _warm_generator(model: RobotModel, cfg: GuideConfig, q0: F64, zones: Any) -> None:
    """Plan and verify a small move on a throwaway generator: the first plan loads
    compiled kernels and ruckig's code, which must not happen in the first cycle."""
    from hgcli.guidance.trajectory import CommandGenerator

    warm = CommandGenerator(model, cfg, q0, zones)
    target = np.clip(q0 + 0.01, model.lower, model.upper)
    for _ in range(8):
        warm.update(target, 0.5)
    warm.brake()
    warm.step()


def _raise_priority(priority: int) -> tuple[str, Any] | None:
    """Put the calling thread (and the threads it starts) under SCHED_FIFO; returns what to
    restore, or None when nothing changed (priority 0, or not allowed here)."""
    import os

    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return None
    try:
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
    except (OSError, AttributeError):
        return ("default (SCHED_FIFO not permitted)", None)
    return (f"SCHED_FIFO {min(priority, 99)}", before)


def _restore_priority(saved: tuple[str, Any] | None) -> None:
    import os

    if saved is None or saved[1] is None:
        return
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, saved[1][0], saved[1][1])


def _percentiles(values_ns: NDArray[Any]) -> dict[str, float]:
    if len(values_ns) == 0:
        return {"count": 0}
    us = np.asarray(values_ns, np.float64) / 1e3
    p = np.percentile(us, [50, 99, 99.9])
    return {"count": len(us), "median_us": float(p[0]), "p99_us": float(p[1]),
            "p999_us": float(p[2]), "max_us": float(us.max()), "mean_us": float(us.mean())}


def run_realtime(session_dir: Path | str, cfg: GuideConfig, opts: RealtimeOptions, *,
                 base2world: ArrayLike | None = None, robot: RobotModel | None = None,
                 stdin: TextIO | None = None,
                 on_status: Callable[[str], None] | None = None,
                 on_ready: Callable[[str], None] | None = None) -> RealtimeResult:
    """Guide the session's robot live; the caller saves ``result.trajectory``.

    ``on_ready`` is called with a line naming the input once everything is loaded and
    warm and the clock starts (a sender can start then: UDP lines sent earlier are only
    queued by the socket); ``on_status`` with a summary line at the end."""
    from hgcli.config import config_to_dict
    from hgcli.frames import check_transform
    from hgcli.guidance.hooks import attach_hooks
    from hgcli.guidance.lead import LeadBound, LeadStats
    from hgcli.guidance.safety import check_commands
    from hgcli.guidance.solver import ST_OK, GuidanceSolver
    from hgcli.guidance.trajectory import CommandGenerator
    from hgcli.guidance.watchdog import STOP_WHY, Watchdog
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import (
        Event,
        Trajectory,
        load_registration,
        registration_sha256,
    )
    from hgcli.session.store import load_session

    cfg.validate()
    opts.validate()
    loading = time.perf_counter()
    d = Path(session_dir)
    if base2world is None:
        b2w = load_registration(d).robot_base2world
        reg_sha = registration_sha256(d) or ""
    else:
        b2w = check_transform(base2world, "the base pose")
        reg_sha = ""
    # In memory, not memory-mapped: numba types read-only (mapped) arrays apart from
    # writable ones, so mapped frames would compile a second kernel in the first engaged
    # frame (seconds on a cold cache), after the warm-up below and inside the clock.
    session = load_session(d, mmap=False)
    man = session.manifest
    model = robot or load_robot(man.robot)
    if len(man.joint_names) != model.dof:
        raise GuidanceError(f"{d}: the session records {len(man.joint_names)} joints but "
                            f"robot {model.name!r} has {model.dof}",
                            hint="guide the session with the robot it was recorded with")
    q0 = np.clip(np.asarray(man.joints_at_seed, np.float64), model.lower, model.upper)
    hands = session.hands
    replay = opts.source == "session"
    if replay and len(hands) == 0:
        raise GuidanceError(f"{d}: the session has no hand frames to replay",
                            hint="or feed a live stream with --stream")
    solver = GuidanceSolver(model, b2w, cfg, q0)
    t0_session = int(hands.t_ns[0]) if len(hands) else 0
    hooks = attach_hooks(solver, cfg, mesh=session.mesh, q_seed=q0, t0_ns=t0_session)
    start_warnings = hooks.start_warnings(q0)
    gen = CommandGenerator(model, cfg, q0, solver.zones)
    dog = Watchdog(cfg.watchdog_s)
    source = None
    parser = None
    paced_file = False
    if not replay:
        from hgcli.guidance.stream import LineSource, StreamParser

        # A file is a captured stream: replayed paced by its time stamps, so no flood;
        # so is stdin redirected from a file (``--stream stdin < hands.jsonl``).
        paced_file = not opts.source.startswith("udp://") and (
            opts.source != "stdin" or _is_regular_file(stdin if stdin is not None
                                                       else sys.stdin))
        parser = StreamParser(max_rate_hz=0.0 if paced_file else opts.max_rate_hz)
        source = LineSource(opts.source, stdin=stdin)
    writer = None
    if opts.mcap is not None:
        from hgcli.io.live_mcap import LiveMcapWriter

        writer = LiveMcapWriter(opts.mcap, model.joint_names)
    viewer = None
    if opts.connect:
        from hgcli.io.live_rerun import LiveRerun

        viewer = LiveRerun(opts.connect, model, b2w, session.mesh)
    # Warm the compiled kernels and caches before the clock starts.
    # (the same array types as the frames, so no kernel compiles in the first frame).
    solver.step(t0_session - 10**9, np.full((2, 26, 3), np.nan, np.float32),
                np.zeros((2, 26), np.uint8), np.full((2, 26, 4), np.nan, np.float32))
    solver.reset(q0)
    if hooks.checker is not None:
        hooks.checker.check(q0, q0)
    _warm_generator(model, cfg, q0, solver.zones)

    loaded = time.perf_counter()
    cycle = cfg.cycle_ns
    shared = _Shared()
    n = model.dof
    frames_rec = _Grow(2 + n + 2, np.float64)       # t, arrival, target, links
    latency = _Grow(3, np.int64)                    # arrival -> handed over, -> started;
    #                                                 the collision check's part
    to_command: list[int] = []                      # arrival -> first command toward it
    events: list[Event] = []
    ev_lock = threading.Lock()
    out_q: queue.Queue[tuple[I64, F64, F64, F64] | None] = queue.Queue()
    origin: dict[str, int] = {}
    first_cmd_pending: dict[int, int] = {}          # seq -> arrival, awaiting a command

    def traj_time(perf_ns: int) -> int:
        return origin["t"] + (perf_ns - origin["wall"])

    # ---- the frame worker ----------------------------------------------------------------
    last_target = q0.copy()
    last_clear = hooks.checker.clearance(q0) if hooks.checker is not None else None
    collision_state = ["free"]

    lead = LeadBound(model, solver.zones, cfg.lead_bound_m)
    lead_stats = LeadStats(cfg.lead_bound_m)

    def follow(t_ns: int, res: Any) -> F64:
        """The frame's target within the lead bound of the latest command (the generator's
        position, read from the command loop: it replaces, never mutates, that array)."""
        link = res.engaged_link
        if link[0] < 0 and link[1] < 0:
            lead_stats.frame(False, t_ns, 0.0, 0.0)
            return np.asarray(res.target_q)
        bounded = lead.apply(res.target_q, gen.p, link, res.grasp_local)
        if bounded.slide_m > 0.0:
            solver.reanchor(bounded.q)
        if lead_stats.frame(True, t_ns, bounded.lead_m, bounded.slide_m):
            with ev_lock:
                events.append(Event(t_ns, "reanchor", -1, "",
                                    f"lead {bounded.lead_m * 1e3:.0f} mm, grasp slid "
                                    f"{bounded.slide_m * 1e3:.0f} mm"))
        return solver.q.copy() if bounded.slide_m > 0.0 else np.asarray(res.target_q)

    def process(t_ns: int, arrival: int, pos: Any, flags: Any, ori: Any) -> None:
        nonlocal last_target, last_clear
        began = time.perf_counter_ns()
        if shared.reset_q is not None:
            solver.reset(shared.reset_q)
            last_target = shared.reset_q.copy()
            shared.reset_q = None
        if shared.braking:
            shared.skipped += 1
            return
        res = solver.step(t_ns, pos, flags, ori)
        target = follow(t_ns, res)
        checked = time.perf_counter_ns()
        if hooks.checker is not None:
            verdict = hooks.checker.check(last_target, target, last_clear)
            last_clear = verdict.clearance
            if verdict.status == "stop" and collision_state[0] != "stop":
                with ev_lock:
                    events.append(Event(t_ns, "collision_stop", -1, verdict.clearance.link,
                                        f"target cut back at {verdict.clearance.distance * 1e3:.0f}"
                                        f" mm from {verdict.clearance.other}"))
            collision_state[0] = verdict.status
            if verdict.status == "stop":
                target = verdict.q
                solver.q[:] = target
        after_check = time.perf_counter_ns()
        last_target = np.array(target, np.float64)
        gain = hooks.gain.last if hooks.gain is not None else float(cfg.gain)
        seq = frames_rec.n
        shared.statuses.append((arrival, res.status))
        first_cmd_pending[seq] = arrival
        if res.status == ST_OK:   # only a held link moves the target (watchdog.py)
            shared.latest = (seq, last_target, gain, arrival)
        handed = time.perf_counter_ns()
        frames_rec.add([t_ns, arrival, *last_target, res.engaged_link[0], res.engaged_link[1]])
        latency.add([handed - arrival, began - arrival, after_check - checked])
        if res.events:
            with ev_lock:
                events.extend(res.events)

    def frame_worker() -> None:
        try:
            if replay:
                wall0, t_first = origin["wall"], origin["t"]
                ori = hands.orientation
                for i in range(len(hands)):
                    if stop_flag.is_set():
                        break
                    due = wall0 + int((int(hands.t_ns[i]) - t_first) / opts.speed)
                    while True:
                        now = time.perf_counter_ns()
                        if now >= due or stop_flag.is_set():
                            break
                        time.sleep(min((due - now) * 1e-9, 0.05))
                    process(int(hands.t_ns[i]), due, hands.position[i], hands.flags[i],
                            ori[i])
            else:
                assert source is not None and parser is not None
                idle_ns = int(opts.idle_timeout_s * 1e9)
                last_line = time.perf_counter_ns()
                while not stop_flag.is_set():
                    try:
                        arrival, line = source.lines.get(timeout=0.02)
                    except queue.Empty:
                        if idle_ns and time.perf_counter_ns() - last_line > idle_ns:
                            break
                        continue
                    if arrival < 0:
                        break
                    last_line = arrival
                    frame = parser.feed(line, arrival)
                    if frame is None:
                        continue
                    if "t" not in origin:
                        origin["wall"] = arrival  # the stream's first frame starts the clock
                        origin["t"] = frame.t_ns
                    if paced_file:
                        arrival = origin["wall"] + int((frame.t_ns - origin["t"]) / opts.speed)
                        while (now := time.perf_counter_ns()) < arrival:
                            if stop_flag.is_set():
                                return
                            time.sleep(min((arrival - now) * 1e-9, 0.05))
                        last_line = arrival
                    process(frame.t_ns, arrival, frame.position, frame.flags,
                            frame.orientation)
        except BaseException as err:  # surfaced by the command loop
            shared.error = err
        finally:
            shared.done = True

    def output_worker() -> None:
        while True:
            item = out_q.get()
            if item is None:
                break
            t, p, v, a = item
            if writer is not None:
                writer.write(t, p, v, a)
            if viewer is not None:
                viewer.log(t, p)

    # ---- the command loop ------------------------------------------------------------------
    stop_flag = threading.Event()
    cmd = _Grow(3 * n + 1, np.float64)   # position, velocity, acceleration, gain
    cyc = _Grow(2, np.int64)             # compute time ns, late flag
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(opts.switch_interval_s)
    scheduling = _raise_priority(opts.priority)
    # A full garbage collection of a heap this size (numba, scipy, trimesh) takes tens of
    # milliseconds; the loops make no reference cycles, so collect now and pause it.
    gc.collect()
    gc.freeze()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    start = time.perf_counter_ns()
    if replay:
        origin["wall"] = start
        origin["t"] = t0_session
    started = replay
    worker = threading.Thread(target=frame_worker, name="frames", daemon=True)
    outputs = threading.Thread(target=output_worker, name="outputs", daemon=True)
    if source is not None:
        source.start()
    worker.start()
    outputs.start()
    if on_ready is not None:
        on_ready(f"ready: reading {opts.source}" if source is not None
                 else "ready: replaying the session's hands")
    seen_seq = -1
    current_gain = float(cfg.gain)
    k = 0
    late = 0
    stops: list[dict[str, Any]] = []
    brake_started: tuple[int, int, str] | None = None  # cycle, last ok arrival ns, reason
    ended_at: int | None = None
    batch_from = 0
    interrupted = False
    deadline_end = start + int(opts.duration_s * 1e9) if opts.duration_s > 0 else None
    try:
        while True:
            if not started:
                # A stream that has not sent a frame yet: its clock is not known; wait.
                if "t" in origin:
                    start, started = origin["wall"], True
                else:
                    if shared.done or shared.error is not None or (
                            deadline_end is not None and time.perf_counter_ns() > deadline_end):
                        break
                    time.sleep(0.001)
                    continue
            due = start + k * cycle
            now = time.perf_counter_ns()
            if now < due:
                time.sleep((due - now) * 1e-9)
            now_traj = origin["t"] + k * cycle
            while shared.statuses:
                arrival, status = shared.statuses.popleft()
                dog.feed(traj_time(arrival), status)
            latest = shared.latest
            if latest is not None and latest[0] != seen_seq:
                seen_seq, target, current_gain, _ = latest
                gen.set_target(target)
            if dog.expired(now_traj):
                duration = gen.brake()
                shared.braking = gen.braking and dog.reason != "lost"  # (watchdog.py)
                events.append(Event(now_traj, dog.event_kind, -1, "",
                                    f"{STOP_WHY[dog.reason]}: braking {duration * 1e3:.0f} ms"))
                brake_started = (k, dog.last_ok_ns, dog.reason)
                if not gen.braking and dog.reason != "lost":
                    shared.reset_q = gen.p.copy()
                    shared.braking = False
            if hooks.scaler is not None:
                scale = hooks.scaler(now_traj, gen.p, gen.v, gen.a, gen.target)
                if scale != gen.speed_scale:   # (most cycles: unchanged, skip the call)
                    gen.set_speed_scale(scale)
            p, v, a = gen.step()
            if shared.braking and not gen.braking:
                shared.reset_q = gen.p.copy()
                shared.braking = False
            if brake_started is not None and not gen.moving:
                rest_ns = now_traj + cycle - brake_started[1]
                stops.append({"from_last_valid_frame_s": rest_ns * 1e-9,
                              "bound_s": cfg.watchdog_s + gen.braking_time_bound(),
                              "reason": brake_started[2]})
                brake_started = None
            done = time.perf_counter_ns()
            is_late = done > due + cycle
            late += int(is_late)
            cmd.add([*p, *v, *a, current_gain])
            cyc.add([done - due, int(is_late)])
            if first_cmd_pending:
                for seq in [s for s in list(first_cmd_pending) if s <= seen_seq]:
                    to_command.append(done - first_cmd_pending.pop(seq))
            k += 1
            if k - batch_from >= OUTPUT_BATCH and (writer is not None or viewer is not None):
                rows = cmd.view()[batch_from:k]
                t_rows = origin["t"] + np.arange(batch_from, k, dtype=np.int64) * cycle
                out_q.put((t_rows, rows[:, :n].copy(), rows[:, n:2 * n].copy(),
                           rows[:, 2 * n:3 * n].copy()))
                batch_from = k
            if shared.error is not None:
                break
            if deadline_end is not None and done > deadline_end:
                break
            if shared.done:
                ended_at = ended_at or k
                at_rest = not gen.moving and not dog.armed and not shared.braking
                if at_rest or (k - ended_at) * cycle > opts.settle_s * 1e9:
                    break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stop_flag.set()
        sys.setswitchinterval(old_switch)
        _restore_priority(scheduling)
        gc.unfreeze()
        if gc_was_enabled:
            gc.enable()
        if source is not None:
            source.stop()
        worker.join(timeout=2.0)
        if k > batch_from and (writer is not None or viewer is not None):
            rows = cmd.view()[batch_from:k]
            t_rows = origin.get("t", 0) + np.arange(batch_from, k, dtype=np.int64) * cycle
            out_q.put((t_rows, rows[:, :n].copy(), rows[:, n:2 * n].copy(),
                       rows[:, 2 * n:3 * n].copy()))
        out_q.put(None)
        outputs.join(timeout=10.0)
        if writer is not None:
            writer.close()
        if viewer is not None:
            viewer.close()
    if shared.error is not None:
        err = shared.error
        if isinstance(err, GuidanceError):
            raise err
        raise GuidanceError(f"real-time guidance stopped: {type(err).__name__}: {err}") from err
    if "t" not in origin:
        raise GuidanceError(f"the hand stream {opts.source!r} sent no frame",
                            hint="check the sender, the address and the line format "
                                 "(docs/realtime.md)")
    rows = cmd.view()
    pos = np.ascontiguousarray(rows[:, :n])
    vel = np.ascontiguousarray(rows[:, n:2 * n])
    acc = np.ascontiguousarray(rows[:, 2 * n:3 * n])
    gain = rows[:, 3 * n].copy()
    t_cmd = origin["t"] + np.arange(len(rows), dtype=np.int64) * cycle
    safety = check_commands(model, solver.zones, cfg, pos, vel, acc)
    fr = frames_rec.view()
    lat = latency.view()
    cycles = cyc.view()
    all_events = sorted(events + hooks.events(), key=lambda e: e.t_ns)
    wall = (time.perf_counter_ns() - origin["wall"]) * 1e-9
    report: dict[str, Any] = {
        "source": opts.source,
        "pace": opts.speed if replay else 1.0,
        "scheduling": scheduling[0] if scheduling else "default",
        "wall_s": wall,
        "interrupted": interrupted,
        "frames": len(fr),
        "commands": len(rows),
        "rate_hz": 1e9 / cycle,
        "frame_latency": _percentiles(lat[:, 0]),
        "frame_wait": _percentiles(lat[:, 1]),
        "frame_compute": _percentiles(lat[:, 0] - lat[:, 1]),
        "frame_collision_check": _percentiles(lat[:, 2]),
        "slowest_frames_s": sorted(((fr[lat[:, 0].argsort()[-5:], 1] - origin["wall"])
                                    * 1e-9).round(3).tolist()) if len(lat) else [],
        "frame_to_command_latency": _percentiles(np.asarray(to_command, np.int64)),
        "cycle_compute": _percentiles(cycles[:, 0]),
        "slowest_cycles_s": sorted((cycles[:, 0].argsort()[-5:] * cycle * 1e-9).round(3)
                                   .tolist()) if len(cycles) else [],
        "late_cycles": late,
        "late_share": late / max(len(rows), 1),
        "watchdog_stops": stops,
        "lead": lead_stats.summary(),
        "mcap": str(opts.mcap) if opts.mcap else None,
        "mcap_messages": writer.messages if writer is not None else 0,
        "safety": dict(safety.to_dict()),
    }
    if parser is not None:
        report["stream"] = parser.stats.to_dict()
        st = parser.stats
        dropped = st.malformed + st.out_of_order + st.duplicate + st.rate_limited
        report["stream"]["dropped"] = dropped
        report["stream"]["dropped_share"] = dropped / max(dropped + st.frames, 1)
        report["stream"]["paced"] = paced_file
    if hooks.checker is not None:
        report.update(hooks.summary(all_events))
    report["warnings"] = start_warnings
    # the offline summary's keys too (pipeline._summary), so reports read alike
    from hgcli.guidance.pipeline import speed_events

    all_events = sorted(all_events + speed_events(t_cmd, safety.link_speed, cfg),
                        key=lambda e: e.t_ns)
    report["frames_skipped_braking"] = shared.skipped
    summary = {"frames": len(fr), "commands": len(rows), "rate_hz": 1e9 / cycle,
               "duration_s": float(fr[-1, 0] - fr[0, 0]) * 1e-9 if len(fr) > 1 else 0.0,
               "engaged_share": float((fr[:, 2 + n:] >= 0).any(axis=1).mean())
               if len(fr) else 0.0,
               "events": {kind: sum(e.kind == kind for e in all_events)
                          for kind in sorted({e.kind for e in all_events})},
               "watchdog_stops": sum(e.kind == "watchdog_stop" for e in all_events),
               "release_stops": sum(e.kind == "release_stop" for e in all_events),
               "frames_skipped_braking": shared.skipped,
               "lead": report["lead"],
               "timing_s": {"load": loaded - loading, "guide": wall},
               "safety": report["safety"], "realtime": report}
    traj = Trajectory(
        joint_names=model.joint_names, link_names=solver.zones.link_names,
        rate_hz=1e9 / cycle, t_ns=t_cmd, position=pos, velocity=vel, acceleration=acc,
        gain=gain, frame_t_ns=fr[:, 0].astype(np.int64),
        frame_target=np.ascontiguousarray(fr[:, 2:2 + n]),
        frame_link=fr[:, 2 + n:].astype(np.int16), events=tuple(all_events),
        summary=summary, config=config_to_dict(cfg), robot_base2world=b2w,
        registration_sha256=reg_sha)
    if on_status is not None:
        on_status(f"{len(fr)} frames, {len(rows)} commands, {late} late cycles")
    return RealtimeResult(traj, report)


def _is_regular_file(stream: TextIO) -> bool:
    """True when ``stream`` reads a regular file (not a terminal, pipe or socket)."""
    import os
    import stat

    try:
        return stat.S_ISREG(os.fstat(stream.fileno()).st_mode)
    except (OSError, ValueError, AttributeError):   # no file descriptor (a test's buffer)
        return False


MOST_DROPPED = 0.5   # a stream that lost more than this share of its frames failed


def check_stream(report: dict[str, Any]) -> None:
    """Raise GuidanceError when the stream's input was mostly dropped (the trajectory is
    written, but a run that guided by a fraction of the hand must not pass quietly)."""
    st = report.get("stream")
    if st is None or st["dropped_share"] <= MOST_DROPPED:
        return
    why = max(("rate_limited", "malformed", "out_of_order", "duplicate"), key=lambda k: st[k])
    raise GuidanceError(
        f"the stream dropped {st['dropped']} of {st['dropped'] + st['frames']} frames "
        f"({100 * st['dropped_share']:.0f} %, mostly {why.replace('_', ' ')}): the robot "
        "was guided by a fraction of the hand",
        hint="give a recorded stream as a file (--stream FILE, or stdin redirected from "
             "it: both are paced by their time stamps); a pipe faster than the flood "
             "limit is cut (docs/realtime.md)" if why == "rate_limited" else
             "check the sender's line format (docs/realtime.md)")


def report_lines(report: dict[str, Any], path: Path) -> list[str]:
    """A few lines for people: what ran, latency, late cycles, stops, what was written."""
    from rich.markup import escape  # warnings quote config keys in [brackets]

    lat = report["frame_latency"]
    cmd = report["frame_to_command_latency"]
    lines = [f"[bold]real time[/] {report['source']} (pace {report['pace']:g}x), "
             f"{report['wall_s']:.1f} s: {report['frames']} frames, {report['commands']} "
             f"commands at {report['rate_hz']:g} Hz"]
    if lat.get("count"):
        lines.append(f"frame latency (arrival to target): median {lat['median_us']:.0f} us, "
                     f"p99 {lat['p99_us']:.0f} us, p99.9 {lat['p999_us']:.0f} us, max "
                     f"{lat['max_us']:.0f} us")
    if cmd.get("count"):
        lines.append(f"arrival to first command: median {cmd['median_us']:.0f} us, p99 "
                     f"{cmd['p99_us']:.0f} us")
    lines.append(f"late cycles: {report['late_cycles']} of {report['commands']} "
                 f"({100 * report['late_share']:.3f} %)")
    for stop in report["watchdog_stops"]:
        kind = "watchdog" if stop["reason"] == "timeout" else stop["reason"]
        lines.append(f"{kind} stop: at rest {stop['from_last_valid_frame_s'] * 1e3:.0f} ms "
                     f"after the last valid frame (bound {stop['bound_s'] * 1e3:.0f} ms)")
    if "stream" in report:
        st = report["stream"]
        lines.append(f"stream: {st['frames']} frames of {st['lines']} lines; malformed "
                     f"{st['malformed']}, out of order {st['out_of_order']}, duplicate "
                     f"{st['duplicate']}, rate limited {st['rate_limited']}")
        lines += [f"[yellow]warning:[/] {escape(w)}" for w in st["warnings"][:5]]
    lines += [f"[yellow]warning:[/] {escape(w)}" for w in report.get("warnings", [])]
    if "collision" in report:
        c = report["collision"]
        lines.append(f"collision: closest {c['min_clearance_m'] * 1e3:.0f} mm "
                     f"({' / '.join(c['closest'])}), margin {c['margin_m'] * 1e3:.0f} mm, "
                     f"{c['slowdowns']} slow-downs, {c['stops']} stops")
    safety = report["safety"]
    bad = sum(v for k, v in safety.items() if k.endswith("violations"))
    lines.append(f"limits: {'ok' if bad == 0 else f'{bad} violations'}")
    if report.get("mcap"):
        lines.append(f"MCAP: {report['mcap']} ({report['mcap_messages']} messages)")
    lines.append(f"trajectory: {path}")
    return lines
