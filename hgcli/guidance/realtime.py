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

The stop monitor (:mod:`~hgcli.guidance.watchdog`, the guide stage's) is fed each frame's
status with the frame's arrival time and asked every cycle: a hand that lets go or is lost,
or a hand stream that stalls while a hand holds a link, makes it fire, the generator brakes
to rest from its current state, and frames are ignored until then (after a loss they are
still solved, so the hand may resume its link). The frame worker bounds each engaged
target's lead over the newest command (:mod:`~hgcli.guidance.lead`). Python threads share one
interpreter lock; the loop lowers the lock's switch interval (``switch_interval_s``) so a
busy worker hands it over within a fraction of a cycle.

:class:`RealtimeRun` reads as its steps: setup (the drivers' one setup,
:func:`hgcli.guidance.setup.load_inputs`, then the source and the outputs) → warm → start
the workers → loop → stop the workers → report. The parts live in
:mod:`~hgcli.guidance.realtime_loop`; the two seams other drivers plug into are the frame
source (:mod:`~hgcli.guidance.realtime_sources`) and the cycle clock
(:mod:`~hgcli.guidance.realtime_clock`).
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.errors import GuidanceError
from hgcli.guidance.realtime_report import check_stream, report_lines
from hgcli.robot.model import F64, RobotModel

if TYPE_CHECKING:
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.lead import LeadBound
    from hgcli.guidance.realtime_clock import CycleClock
    from hgcli.guidance.realtime_loop import (
        CommandHook,
        CommandLoop,
        FrameWorker,
        OutputWorker,
        Records,
    )
    from hgcli.guidance.realtime_sources import FrameFeed, FrameSource
    from hgcli.guidance.setup import GuideInputs
    from hgcli.session.artifacts import Event, Trajectory

    ClockFactory = Callable[[RobotModel, Any], CycleClock]   # (robot, zones) -> clock

__all__ = ["RealtimeOptions", "RealtimeResult", "RealtimeRun", "RealtimeStoppedError",
           "check_stream", "report_lines", "run_realtime"]
WORKER_JOIN_S = 2.0        # s; the frame worker's time to see the stop
OUTPUT_JOIN_S = 10.0       # s; the output worker's time to write what is queued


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


class RealtimeStoppedError(GuidanceError):
    """Guidance ended by an error after commands went out: ``result`` holds what was
    commanded up to then, for the caller to save like a normal result."""

    def __init__(self, message: str, result: RealtimeResult) -> None:
        super().__init__(message)
        self.result = result


def warm_generator(model: RobotModel, cfg: GuideConfig, q0: F64, zones: Any) -> None:
    """Plan and verify a small move on a throwaway generator: the first plan loads
    compiled kernels and ruckig's code, which must not happen in the first cycle."""
    from hgcli.guidance.trajectory import CommandGenerator

    warm = CommandGenerator(model, cfg, q0, zones)
    target = np.clip(q0 + 0.01, model.lower, model.upper)
    for _ in range(8):
        warm.update(target, 0.5)
    warm.brake()
    warm.step()


class _ProcessTuning:
    """The interpreter settings a run changes, and restores: the lock's switch interval,
    the scheduling priority, and the garbage collector (paused: a full collection of a
    heap this size (numba, scipy, trimesh) takes tens of milliseconds, and the loops make
    no reference cycles)."""

    def __init__(self, switch_interval_s: float, priority: int) -> None:
        from hgcli.scheduling import priority_raised

        self.old_switch = sys.getswitchinterval()
        sys.setswitchinterval(switch_interval_s)
        self._priority = contextlib.ExitStack()
        raised = self._priority.enter_context(priority_raised(priority))
        self.label = (f"SCHED_FIFO {min(priority, 99)}" if raised
                      else "default (SCHED_FIFO not permitted)"
                      if priority > 0 and hasattr(os, "sched_setscheduler") else "default")
        gc.collect()
        gc.freeze()
        self.gc_was_enabled = gc.isenabled()
        gc.disable()

    def restore(self) -> None:
        sys.setswitchinterval(self.old_switch)
        self._priority.close()
        gc.unfreeze()
        if self.gc_was_enabled:
            gc.enable()


class RealtimeRun:
    """One ``guide --realtime`` run, as its steps: construct (setup), :meth:`warm`,
    :meth:`start_workers`, :meth:`loop`, :meth:`stop_workers`, :meth:`result`
    (:func:`run_realtime` calls them in that order).

    ``clock`` replaces the timer clock (a robot driver's cycles); ``source`` replaces the
    source ``opts.source`` names (another live input); ``inputs``: the session already
    loaded and checked by :func:`~hgcli.guidance.setup.load_inputs` (with ``mmap=False``),
    in place of loading ``session_dir`` again."""

    def __init__(self, session_dir: Path | str, cfg: GuideConfig, opts: RealtimeOptions, *,
                 base2world: ArrayLike | None = None, robot: RobotModel | None = None,
                 stdin: TextIO | None = None, source: FrameSource | None = None,
                 make_clock: ClockFactory | None = None,
                 on_command: CommandHook | None = None,
                 inputs: GuideInputs | None = None) -> None:
        from hgcli.guidance.lead import LeadBound
        from hgcli.guidance.realtime_clock import TimerClock
        from hgcli.guidance.realtime_loop import Records, Shared
        from hgcli.guidance.realtime_sources import Origin, make_source
        from hgcli.guidance.setup import load_inputs

        opts.validate()
        self.loading = time.perf_counter()
        self.loaded = self.loading
        self.cfg, self.opts = cfg, opts
        self.on_command = on_command
        self.replay = source is None and opts.source == "session"
        # In memory, not memory-mapped: numba types read-only (mapped) arrays apart from
        # writable ones, so mapped frames would compile a second kernel in the first engaged
        # frame (seconds on a cold cache), after the warm-up below and inside the clock.
        self.inputs: GuideInputs = inputs or load_inputs(
            session_dir, cfg, base2world=base2world, robot=robot, need_hands=self.replay,
            mmap=False)
        inp = self.inputs
        self.source: FrameSource = source or make_source(
            opts.source, inp.session.hands, speed=opts.speed,
            idle_timeout_s=opts.idle_timeout_s, max_rate_hz=opts.max_rate_hz,
            max_age_s=cfg.watchdog_s, stdin=stdin)
        self.clock: CycleClock = (make_clock(inp.model, inp.solver.zones)
                                  if make_clock is not None else TimerClock(cfg.cycle_ns))
        self.q_start: F64 = inp.q0
        self.link_report: dict[str, Any] | None = None
        self.outputs = _outputs(opts, inp)
        self.origin = Origin()
        self.shared = Shared()
        self.records: Records = Records(inp.model.dof)
        self.lead: LeadBound = LeadBound(inp.model, inp.solver.zones, cfg.lead_bound_m)
        self.frame_worker, self.command_loop = self._parts()
        self.stop_flag = threading.Event()
        self.threads: list[threading.Thread] = []
        self.tuning: _ProcessTuning | None = None

    def warm(self) -> None:
        """Compile and load everything the first frame and cycle would (the same array
        types as the frames, so no kernel compiles inside the clock)."""
        from hgcli.guidance.realtime_sources import empty_hand_frame

        inp = self.inputs
        inp.solver.step(inp.t0_ns - 10**9, *empty_hand_frame())
        inp.solver.reset(inp.q0)
        if inp.hooks.checker is not None:
            inp.hooks.checker.check(inp.q0, inp.q0)
        warm_generator(inp.model, self.cfg, inp.q0, inp.solver.zones)
        self.loaded = time.perf_counter()

    def connect(self) -> None:
        """Start the clock's controller link, now that everything is warm; a robot's
        measured joints replace the session's seed as where the guidance starts."""
        inp = self.inputs
        q = inp.model.check_joints(self.clock.connect(inp.q0),
                                   what="the robot's measured joints")
        if not np.array_equal(q, inp.q0):
            inp.solver.reset(q)
            self.q_start = q
        if not np.array_equal(q, inp.q0) or self.clock.position_limits() is not None:
            self.frame_worker, self.command_loop = self._parts()

    def start_workers(self, on_ready: Callable[[str], None] | None = None) -> None:
        """Tune the interpreter, start the clock (a replay's) and the worker threads."""
        opts = self.opts
        self.tuning = _ProcessTuning(opts.switch_interval_s, opts.priority)
        start = time.perf_counter_ns()
        if self.source.start_t_ns is not None:
            self.origin.set(start, self.source.start_t_ns)
        self.command_loop.deadline_ns = (start + int(opts.duration_s * 1e9)
                                         if opts.duration_s > 0 else None)
        self.threads = [
            threading.Thread(target=self.frame_worker.run, name="frames", daemon=True,
                             args=(self.source, self.origin, self.stop_flag)),
            threading.Thread(target=self.outputs.run, name="outputs", daemon=True)]
        self.source.open()
        for thread in self.threads:
            thread.start()
        if on_ready is not None:
            on_ready(self.source.ready_line)

    def _parts(self) -> tuple[FrameWorker, CommandLoop]:
        """The frame worker (bounding the lead over the command loop's generator) and the
        command loop (generator and watchdog at ``q0``)."""
        from hgcli.guidance.realtime_loop import CommandLoop, FrameWorker, LeadFollower
        from hgcli.guidance.trajectory import CommandGenerator
        from hgcli.guidance.watchdog import Watchdog

        inp, cfg = self.inputs, self.cfg
        hooks = inp.hooks
        q0 = self.q_start
        gen = CommandGenerator(inp.model, cfg, q0, inp.solver.zones,
                               limits=self.clock.position_limits())
        follower = LeadFollower(self.lead, gen, inp.solver, self.records)
        worker = FrameWorker(inp.solver, hooks.checker, hooks.gain, float(cfg.gain), q0,
                             self.shared, self.records, follower)
        loop = CommandLoop(gen, Watchdog(cfg.watchdog_s), hooks.scaler, cfg, self.clock,
                           self.origin, self.shared, self.records, self.outputs,
                           settle_s=self.opts.settle_s, deadline_ns=None,
                           on_command=self.on_command)
        return worker, loop

    def loop(self) -> None:
        """The controller cycles on the caller's thread, until the input ends."""
        self.command_loop.run()

    def stop_workers(self) -> None:
        """Stop the input and the workers, send the last commands out, restore the
        interpreter's settings, and close the outputs."""
        reason = ("interrupted (Ctrl-C)" if self.command_loop.state.interrupted
                  else "guidance ended")
        self.link_report = self.clock.close(reason)
        self.stop_flag.set()
        if self.tuning is not None:
            self.tuning.restore()
        self.source.close()
        frames, outputs = self.threads
        frames.join(timeout=WORKER_JOIN_S)
        self.command_loop.flush()
        self.outputs.queue.put(None)
        outputs.join(timeout=OUTPUT_JOIN_S)
        self.outputs.close()

    def result(self) -> RealtimeResult:
        """The trajectory and the report (after :meth:`stop_workers`); the worker's
        error, or a stream that sent nothing, raised as a GuidanceError."""
        err = self.shared.error
        failure = None
        if err is not None:
            failure = err if isinstance(err, GuidanceError) else GuidanceError(
                f"real-time guidance stopped: {type(err).__name__}: {err}")
            if not self.origin.known:   # nothing was commanded
                raise failure from err
        if not self.origin.known:
            raise GuidanceError(f"the hand stream {self.opts.source!r} sent no frame",
                                hint="check the sender, the address and the line format "
                                     "(docs/realtime.md)")
        wall_s = (time.perf_counter_ns() - self.origin.wall) * 1e-9
        follower = self.frame_worker.follower
        lead = follower.stats.summary() if follower is not None else {}
        traj, safety = self._trajectory(lead, wall_s)
        report = self._report(safety, lead, wall_s, traj.events)
        traj.summary["realtime"] = report
        if failure is not None:   # what went out is kept, whatever ended the run
            raise RealtimeStoppedError(str(failure), RealtimeResult(traj, report)) from err
        return RealtimeResult(traj, report)

    def _trajectory(self, lead: dict[str, Any],
                    wall_s: float) -> tuple[Trajectory, dict[str, Any]]:
        """The recorded commands and frames as a trajectory (its summary with the offline
        one's keys, so reports read alike), and their limit check."""
        from hgcli.config import config_to_dict
        from hgcli.guidance.pipeline import speed_events
        from hgcli.guidance.safety import check_commands
        from hgcli.session.artifacts import Trajectory

        inp, cfg, rec = self.inputs, self.cfg, self.records
        n, cycle = inp.model.dof, cfg.cycle_ns
        rows = rec.commands.view()
        pos = np.ascontiguousarray(rows[:, :n])
        vel = np.ascontiguousarray(rows[:, n:2 * n])
        acc = np.ascontiguousarray(rows[:, 2 * n:3 * n])
        t_cmd = self.origin.t + np.arange(len(rows), dtype=np.int64) * cycle
        checked = check_commands(inp.model, inp.solver.zones, cfg, pos, vel, acc)
        safety = dict(checked.to_dict())
        fr = rec.frames.view()
        events = sorted(rec.events + inp.hooks.events()
                        + speed_events(t_cmd, checked.link_speed, cfg), key=lambda e: e.t_ns)
        summary = self._summary(fr, len(rows), events, lead, wall_s)
        summary["safety"] = safety
        traj = Trajectory(
            joint_names=inp.model.joint_names, link_names=inp.solver.zones.link_names,
            rate_hz=1e9 / cycle, t_ns=t_cmd,
            position=pos, velocity=vel, acceleration=acc, gain=rows[:, 3 * n].copy(),
            frame_t_ns=fr[:, 0].astype(np.int64),
            frame_target=np.ascontiguousarray(fr[:, 2:2 + n]),
            frame_link=fr[:, 2 + n:].astype(np.int16), events=tuple(events),
            summary=summary, config=config_to_dict(cfg), robot_base2world=inp.base2world,
            registration_sha256=inp.registration_sha256)
        return traj, safety

    def _summary(self, fr: NDArray[Any], commands: int, events: list[Event],
                 lead: dict[str, Any], wall_s: float) -> dict[str, Any]:
        """The trajectory summary's counts (``fr`` the recorded frames' rows)."""
        n = self.inputs.model.dof
        kinds = sorted({e.kind for e in events})
        return {
            "frames": len(fr), "commands": commands, "rate_hz": 1e9 / self.cfg.cycle_ns,
            "duration_s": float(fr[-1, 0] - fr[0, 0]) * 1e-9 if len(fr) > 1 else 0.0,
            "engaged_share": float((fr[:, 2 + n:] >= 0).any(axis=1).mean())
            if len(fr) else 0.0,
            "events": {kind: sum(e.kind == kind for e in events) for kind in kinds},
            "watchdog_stops": sum(e.kind == "watchdog_stop" for e in events),
            "release_stops": sum(e.kind == "release_stop" for e in events),
            "frames_skipped_braking": self.shared.skipped,
            "lead": lead,
            "timing_s": {"load": self.loaded - self.loading, "guide": wall_s}}

    def _report(self, safety: dict[str, Any], lead: dict[str, Any], wall_s: float,
                events: Sequence[Event]) -> dict[str, Any]:
        from hgcli.guidance.realtime_report import latency_report

        opts, inp, state = self.opts, self.inputs, self.command_loop.state
        writer = self.outputs.writer
        report: dict[str, Any] = {
            "source": opts.source,
            "pace": opts.speed if self.replay else 1.0,
            "scheduling": self.tuning.label if self.tuning is not None else "default",
            "wall_s": wall_s,
            "interrupted": state.interrupted,
            **latency_report(self.records, state, self.origin.wall, self.cfg.cycle_ns),
            "lead": lead,
            "mcap": str(opts.mcap) if opts.mcap else None,
            "mcap_messages": writer.messages if writer is not None else 0,
            "safety": safety,
        }
        stats = self.source.stats()
        if stats is not None:
            report["stream"] = stats
        if inp.hooks.checker is not None:
            report.update(inp.hooks.summary(events))
        report["warnings"] = list(inp.warnings)
        report["frames_skipped_braking"] = self.shared.skipped
        if self.link_report is not None:
            report["rsi"] = self.link_report
            report["warnings"] += list(self.link_report.get("warnings", []))
        return report


def _outputs(opts: RealtimeOptions, inp: GuideInputs) -> OutputWorker:
    from hgcli.guidance.realtime_loop import OutputWorker

    writer = viewer = None
    if opts.mcap is not None:
        from hgcli.io.live_mcap import LiveMcapWriter

        writer = LiveMcapWriter(opts.mcap, inp.model.joint_names)
    if opts.connect:
        from hgcli.io.live_rerun import LiveRerun

        viewer = LiveRerun(opts.connect, inp.model, inp.base2world, inp.session.mesh)
    return OutputWorker(writer, viewer)


def run_realtime(session_dir: Path | str, cfg: GuideConfig, opts: RealtimeOptions, *,
                 base2world: ArrayLike | None = None, robot: RobotModel | None = None,
                 stdin: TextIO | None = None,
                 on_status: Callable[[str], None] | None = None,
                 on_ready: Callable[[str], None] | None = None,
                 make_clock: ClockFactory | None = None, feed: FrameFeed | None = None,
                 on_command: CommandHook | None = None,
                 inputs: GuideInputs | None = None) -> RealtimeResult:
    """Guide the session's robot live; the caller saves ``result.trajectory``.

    ``on_ready`` is called with a line naming the input once everything is loaded and
    warm and the clock starts (a sender can start then: UDP lines sent earlier are only
    queued by the socket); ``on_status`` with a summary line at the end. ``make_clock``
    (robot, zones) gives a controller's clock (``--rsi``) in place of the timer; ``feed``
    a live input that decodes its own frames in place of ``opts.source``; ``on_command``
    sees each command as it goes out; ``inputs`` the session as the caller already loaded
    it (:class:`RealtimeRun`)."""
    from hgcli.guidance.realtime_sources import FeedSource

    source = FeedSource(feed, opts.source) if feed is not None else None
    run = RealtimeRun(session_dir, cfg, opts, base2world=base2world, robot=robot,
                      stdin=stdin, source=source, make_clock=make_clock,
                      on_command=on_command, inputs=inputs)
    run.warm()
    run.connect()
    run.start_workers(on_ready)
    try:
        run.loop()
    finally:
        run.stop_workers()
    result = run.result()
    if on_status is not None:
        r = result.report
        on_status(f"{r['frames']} frames, {r['commands']} commands, {r['late_cycles']} "
                  "late cycles")
    return result
