"""The real-time loop's parts: the frame worker, the output worker and the command loop.

Each part is an object with its state in attributes, callable without threads: a test
feeds :meth:`FrameWorker.process` a frame and runs :meth:`CommandLoop.cycle` for one
controller cycle. :mod:`hgcli.guidance.realtime` puts them on threads and runs them.

What the frame worker hands the command loop goes through :class:`Shared` (reference swaps
of whole values, which are atomic under the interpreter lock); what both record goes into
:class:`Records`.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import I64
from hgcli.guidance.types import ST_OK
from hgcli.robot.model import F64

if TYPE_CHECKING:
    from hgcli.guidance.collision import CollisionChecker
    from hgcli.guidance.collision_scaler import CollisionScaler
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.lead import LeadBound
    from hgcli.guidance.realtime_clock import CycleClock
    from hgcli.guidance.realtime_sources import FrameSource, HandFrame, Origin
    from hgcli.guidance.scaling import GainSchedule
    from hgcli.guidance.solver import GuidanceSolver
    from hgcli.guidance.trajectory import CommandGenerator
    from hgcli.guidance.types import FrameResult
    from hgcli.guidance.watchdog import Watchdog
    from hgcli.io.live_mcap import LiveMcapWriter
    from hgcli.io.live_rerun import LiveRerun
    from hgcli.session.artifacts import Event

OUTPUT_BATCH = 12          # cycles per batch for the output worker (48 ms at 250 Hz)
#: ``on_command(frame_line, engaged_link, position, gain, stop)``, every cycle, on the
#: command loop's thread (so it must only hand over): the source's number of the newest
#: frame the command used (-1 before any), its engaged link (-1: none), the commanded
#: joints, the gain, and ``"watchdog"`` (any stop: a release, a lost hand, the watchdog) /
#: ``"collision"`` while such a stop holds, else "".
CommandHook = Callable[[int, int, F64, float, str], None]
ORIGIN_POLL_S = 0.001      # s; the loop's poll for a stream's first frame


def _nothing() -> None:
    return None


class Grow:
    """A growing float64/int64 table, kept in fixed chunks: adding a row never copies the
    rows before it. (Doubling one array copied a long run's table with the interpreter lock
    held: at 32 768 commands that took longer than the few commands a robot's link keeps
    ready, and the robot braked.) One thread adds; another may read rows already added."""

    CHUNK = 4096

    def __init__(self, width: int, dtype: type = np.float64) -> None:
        self.width, self.dtype = width, dtype
        self.chunks: list[NDArray[Any]] = [np.zeros((self.CHUNK, width), dtype)]
        self.n = 0

    def add(self, row: ArrayLike) -> None:
        i = self.n % self.CHUNK
        if i == 0 and self.n:
            self.chunks.append(np.zeros((self.CHUNK, self.width), self.dtype))
        self.chunks[self.n // self.CHUNK][i] = row
        self.n += 1

    def rows(self, start: int, stop: int) -> NDArray[Any]:
        """Rows ``start .. stop - 1`` (a copy)."""
        stop = min(stop, self.n)
        if stop <= start:
            return np.zeros((0, self.width), self.dtype)
        c = self.CHUNK
        parts = [self.chunks[k][max(start - k * c, 0):min(stop - k * c, c)]
                 for k in range(start // c, (stop - 1) // c + 1)]
        return np.concatenate(parts)

    def view(self) -> NDArray[Any]:
        """Every row added (a copy)."""
        return self.rows(0, self.n)


@dataclass
class Shared:
    """What the frame worker hands the command loop, and back (braking, a reset)."""

    latest: tuple[int, F64, float, int] | None = None   # seq, target, gain, arrival ns
    statuses: deque[tuple[int, int]] = field(default_factory=deque)  # arrival ns, status
    reset_q: F64 | None = None
    braking: bool = False
    skipped: int = 0          # frames that arrived while the robot braked to rest
    collision_stop: bool = False
    done: bool = False
    error: BaseException | None = None


class Records:
    """What the run records for the trajectory and the report (``n`` joints)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.frames = Grow(2 + n + 2, np.float64)      # t, arrival, target, links
        self.latency = Grow(3, np.int64)   # arrival -> handed over, -> started; collision
        self.to_command: list[int] = []                # arrival -> first command toward it
        self.first_cmd_pending: dict[int, int] = {}    # seq -> arrival, awaiting a command
        self.frame_lines: list[tuple[int, int]] = []   # seq -> source's frame number, link
        self.commands = Grow(3 * n + 1, np.float64)    # position, velocity, accel., gain
        self.cycles = Grow(2, np.int64)                # compute time ns, late flag
        self.events: list[Event] = []
        self.events_lock = threading.Lock()

    def command_rows(self, start: int, stop: int, t0_ns: int,
                     cycle_ns: int) -> tuple[I64, F64, F64, F64]:
        """Commands ``start .. stop - 1``: times (B,), position, velocity, acceleration
        (B, n) (copies, for another thread)."""
        n = self.n
        rows = self.commands.rows(start, stop)
        t = t0_ns + np.arange(start, stop, dtype=np.int64) * cycle_ns
        return t, rows[:, :n].copy(), rows[:, n:2 * n].copy(), rows[:, 2 * n:3 * n].copy()


class LeadFollower:
    """The bounded lead (:mod:`hgcli.guidance.lead`) in the frame worker: an engaged
    frame's target within the bound of the newest command (the generator's position, read
    from the command loop's thread: the generator replaces, never mutates, that array), the
    solver re-anchored where the target was pulled back, and the lead per engagement in
    :attr:`stats`."""

    def __init__(self, bound: LeadBound, gen: CommandGenerator, solver: GuidanceSolver,
                 records: Records) -> None:
        from hgcli.guidance.lead import LeadStats

        self.bound, self.gen, self.solver, self.records = bound, gen, solver, records
        self.stats = LeadStats(bound.bound_m)

    def target(self, t_ns: int, res: FrameResult) -> F64:
        """The frame's target (n,), pulled back to the bound when it leads too far."""
        link = res.engaged_link
        if link[0] < 0 and link[1] < 0:
            self.stats.frame(False, t_ns, 0.0, 0.0)
            return np.asarray(res.target_q)
        bounded = self.bound.apply(res.target_q, self.gen.p, link, res.grasp_local)
        if bounded.slide_m > 0.0:
            self.solver.reanchor(bounded.q)
        if self.stats.frame(True, t_ns, bounded.lead_m, bounded.slide_m):
            from hgcli.guidance.lead import reanchor_event

            with self.records.events_lock:
                self.records.events.append(reanchor_event(t_ns, bounded))
        return self.solver.q.copy() if bounded.slide_m > 0.0 else np.asarray(res.target_q)


class FrameWorker:
    """Solves each frame as it arrives, bounds its lead (with a ``follower``), cuts the
    target back at the collision margin, and hands it to the command loop; frames are
    ignored (and counted) while the robot brakes. Only a frame whose hand holds a link
    (``ST_OK``) gives the command loop a target: a lost hand's stale target is never
    driven to (:mod:`hgcli.guidance.watchdog`)."""

    def __init__(self, solver: GuidanceSolver, checker: CollisionChecker | None,
                 gain: GainSchedule | None, cfg_gain: float, q0: F64, shared: Shared,
                 records: Records, follower: LeadFollower | None = None) -> None:
        self.solver, self.checker, self.gain, self.cfg_gain = solver, checker, gain, cfg_gain
        self.shared, self.records = shared, records
        self.follower = follower
        self.last_target = q0.copy()
        self.last_clear = checker.clearance(q0) if checker is not None else None
        self.collision_state = "free"
        self.max_age_ns: int | None = None     # the source's: stale frames are not acted on
        self.on_stale: Callable[[], None] = _nothing

    def process(self, frame: HandFrame) -> None:
        """One frame: solve, check, hand over, record."""
        began = time.perf_counter_ns()
        shared, rec = self.shared, self.records
        if shared.reset_q is not None:
            self.solver.reset(shared.reset_q)
            self.last_target = shared.reset_q.copy()
            shared.reset_q = None
        if shared.braking:
            shared.skipped += 1
            return
        res = self.solver.step(frame.t_ns, frame.position, frame.flags, frame.orientation)
        target = (self.follower.target(frame.t_ns, res) if self.follower is not None
                  else res.target_q)
        checked = time.perf_counter_ns()
        target = self._checked(frame.t_ns, target)
        after_check = time.perf_counter_ns()
        if self.max_age_ns is not None and after_check - frame.arrival_ns > self.max_age_ns:
            self.on_stale()   # late past the watchdog time: never acted on
            return
        self.last_target = np.array(target, np.float64)
        gain = self.gain.last if self.gain is not None else self.cfg_gain
        seq = rec.frames.n
        arrival = frame.arrival_ns
        shared.statuses.append((arrival, res.status))
        rec.first_cmd_pending[seq] = arrival
        # before the command loop can see seq: the link either hand holds (-1: none)
        rec.frame_lines.append((frame.line, int(max(res.engaged_link))))
        if res.status == ST_OK:
            shared.latest = (seq, self.last_target, gain, arrival)
        handed = time.perf_counter_ns()
        rec.frames.add([frame.t_ns, arrival, *self.last_target, res.engaged_link[0],
                        res.engaged_link[1]])
        rec.latency.add([handed - arrival, began - arrival, after_check - checked])
        if res.events:
            with rec.events_lock:
                rec.events.extend(res.events)

    def _checked(self, t_ns: int, target: F64) -> F64:
        """``target``, or where the collision check cut the motion to it back."""
        if self.checker is None:
            return target
        from hgcli.session.artifacts import Event

        verdict = self.checker.check(self.last_target, target, self.last_clear)
        self.last_clear = verdict.clearance
        if verdict.status == "stop" and self.collision_state != "stop":
            c = verdict.clearance
            with self.records.events_lock:
                self.records.events.append(Event(
                    t_ns, "collision_stop", -1, c.link,
                    f"target cut back at {c.distance * 1e3:.0f} mm from {c.other}"))
        self.collision_state = verdict.status
        self.shared.collision_stop = verdict.status == "stop"
        if verdict.status == "stop":
            target = verdict.q
            self.solver.q[:] = target
        return target

    def run(self, source: FrameSource, origin: Origin, stop: threading.Event) -> None:
        """The worker thread: every frame of ``source``; an error is left for the loop."""
        self.max_age_ns, self.on_stale = source.max_age_ns, source.drop_stale
        try:
            for frame in source.frames(origin, stop):
                self.process(frame)
        except BaseException as err:  # surfaced by the command loop
            self.shared.error = err
        finally:
            self.shared.done = True


class OutputWorker:
    """Writes batches of commands to the live MCAP file and the viewer, off the clock."""

    def __init__(self, writer: LiveMcapWriter | None, viewer: LiveRerun | None) -> None:
        self.writer, self.viewer = writer, viewer
        self.queue: queue.Queue[tuple[I64, F64, F64, F64] | None] = queue.Queue()

    @property
    def active(self) -> bool:
        return self.writer is not None or self.viewer is not None

    def run(self) -> None:
        """The worker thread: batches until ``None``."""
        while True:
            item = self.queue.get()
            if item is None:
                break
            t, p, v, a = item
            if self.writer is not None:
                self.writer.write(t, p, v, a)
            if self.viewer is not None:
                self.viewer.log(t, p)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.viewer is not None:
            self.viewer.close()


@dataclass
class LoopState:
    """The command loop's counters: cycle ``k``, late cycles, the newest target taken
    (``seen_seq``), the gain in force, the stop in progress (its cycle, the last valid
    frame's time and the watchdog's reason), the cycle the input ended, the first cycle
    not yet sent to the output worker, finished stops, and whether Ctrl-C ended the loop."""

    gain: float
    k: int = 0
    late: int = 0
    seen_seq: int = -1
    brake_started: tuple[int, int, str] | None = None
    ended_at: int | None = None
    batch_from: int = 0
    stops: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False


class CommandLoop:
    """The controller cycles: watchdog, newest target, collision speed scale, one command.

    ``deadline_ns``: stop after this perf-counter time (None: when the input ends and the
    robot is at rest, or ``settle_s`` after the input ended)."""

    def __init__(self, gen: CommandGenerator, dog: Watchdog, scaler: CollisionScaler | None,
                 cfg: GuideConfig, clock: CycleClock, origin: Origin, shared: Shared,
                 records: Records, outputs: OutputWorker, *, settle_s: float,
                 deadline_ns: int | None, on_command: CommandHook | None = None) -> None:
        self.gen, self.dog, self.scaler, self.cfg = gen, dog, scaler, cfg
        self.clock, self.origin, self.shared, self.records = clock, origin, shared, records
        self.outputs = outputs
        self.cycle_ns = cfg.cycle_ns
        self.settle_s = settle_s
        self.deadline_ns = deadline_ns
        self.on_command = on_command
        self.state = LoopState(gain=float(cfg.gain))
        self._ahead = (np.empty((clock.plan_ahead, 3, gen.dof)) if clock.plan_ahead > 0
                       else None)

    def wait_for_origin(self) -> bool:
        """Wait for a stream's first frame (its clock is not known before); start the
        cycle clock there. False when the input ended, failed or the deadline passed."""
        shared = self.shared
        while not self.origin.known:
            if shared.done or shared.error is not None or (
                    self.deadline_ns is not None
                    and time.perf_counter_ns() > self.deadline_ns):
                return False
            time.sleep(ORIGIN_POLL_S)
        self.clock.start(self.origin.wall)
        return True

    def run(self) -> None:
        """Cycles until :meth:`finished` (Ctrl-C ends the loop as an interruption)."""
        try:
            if not self.wait_for_origin():
                return
            while True:
                done = self.cycle()
                if done is None or self.finished(done):
                    break
        except KeyboardInterrupt:
            self.state.interrupted = True
        except Exception as err:  # saved with what was commanded, then reported
            self.shared.error = self.shared.error or err

    def cycle(self) -> int | None:
        """One controller cycle: wait for it, compute, record; returns when it was done
        (None: the controller's link ended)."""
        st, gen, shared = self.state, self.gen, self.shared
        k = st.k
        due = self.clock.wait(k)
        if due is None:
            return None
        ran = self.clock.take_over(k)
        if ran is not None:       # held up: the robot went on along the plan ahead
            gen.resync(ran)
            done = time.perf_counter_ns()
            for p, v, a in ran:
                self._record(due - self.cycle_ns, done, p, v, a)
            k = st.k
        now_traj = self.origin.t + k * self.cycle_ns
        self._take_frames()
        self._watch(k, now_traj)
        if self.scaler is not None:
            scale = self.scaler(now_traj, gen.p, gen.v, gen.a, gen.target)
            if scale != gen.speed_scale:   # (most cycles: unchanged, skip the call)
                gen.set_speed_scale(scale)
        p, v, a = gen.step()
        self.clock.deliver(k, p, v, a,
                           gen.preview(self._ahead) if self._ahead is not None else None)
        if shared.braking and not gen.braking:
            shared.reset_q = gen.p.copy()
            shared.braking = False
        if st.brake_started is not None and not gen.moving:
            rest_ns = now_traj + self.cycle_ns - st.brake_started[1]
            st.stops.append({"from_last_valid_frame_s": rest_ns * 1e-9,
                             "bound_s": self.cfg.watchdog_s + gen.braking_time_bound(),
                             "reason": st.brake_started[2]})
            st.brake_started = None
        if self.on_command is not None:
            self._tell(p)
        done = time.perf_counter_ns()
        self._record(due, done, p, v, a)
        return done

    def _tell(self, p: F64) -> None:
        """The cycle's command to the ``on_command`` hook, with what it came from."""
        st, shared = self.state, self.shared
        assert self.on_command is not None
        line, link = self.records.frame_lines[st.seen_seq] if st.seen_seq >= 0 else (-1, -1)
        stop = ("watchdog" if self.gen.braking or shared.braking
                else "collision" if shared.collision_stop else "")
        self.on_command(line, link, p, st.gain, stop)

    def _take_frames(self) -> None:
        """Feed the watchdog the frames' statuses; take the newest target."""
        shared, st = self.shared, self.state
        while shared.statuses:
            arrival, status = shared.statuses.popleft()
            self.dog.feed(self.origin.traj_time(arrival), status)
        latest = shared.latest
        if latest is not None and latest[0] != st.seen_seq:
            st.seen_seq, target, st.gain, _ = latest
            self.gen.set_target(target)

    def _watch(self, k: int, now_traj: int) -> None:
        """A hand that let go or was lost, or a stalled stream: brake to rest from the
        current state. After a release or a timeout the worker ignores frames until the
        robot rests, then starts over there; after a loss it keeps solving, so a hand that
        comes back in time resumes its link (:mod:`hgcli.guidance.watchdog`)."""
        from hgcli.guidance.watchdog import STOP_WHY
        from hgcli.session.artifacts import Event

        gen, shared, dog = self.gen, self.shared, self.dog
        if not dog.expired(now_traj):
            return
        duration = gen.brake()
        start_over = dog.reason != "lost"
        shared.braking = gen.braking and start_over
        self.records.events.append(Event(
            now_traj, dog.event_kind, -1, "",
            f"{STOP_WHY[dog.reason]}: braking {duration * 1e3:.0f} ms"))
        self.state.brake_started = (k, dog.last_ok_ns, dog.reason)
        if not gen.braking and start_over:
            shared.reset_q = gen.p.copy()
            shared.braking = False

    def _record(self, due: int, done: int, p: F64, v: F64, a: F64) -> None:
        st, rec = self.state, self.records
        is_late = self.clock.is_late(due, done)
        st.late += int(is_late)
        rec.commands.add([*p, *v, *a, st.gain])
        rec.cycles.add([done - due, int(is_late)])
        pending = rec.first_cmd_pending
        if pending:
            for seq in [s for s in list(pending) if s <= st.seen_seq]:
                rec.to_command.append(done - pending.pop(seq))
        st.k += 1
        if st.k - st.batch_from >= OUTPUT_BATCH and self.outputs.active:
            self.flush()

    def flush(self) -> None:
        """Send the commands not yet sent to the output worker."""
        st = self.state
        if st.k > st.batch_from and self.outputs.active:
            self.outputs.queue.put(self.records.command_rows(st.batch_from, st.k,
                                                             self.origin.t, self.cycle_ns))
            st.batch_from = st.k

    def finished(self, done: int) -> bool:
        """Whether the loop ends after a cycle done at ``done``: the worker failed, the
        deadline passed, or the input ended and the robot is at rest (or settled long
        enough)."""
        st, shared = self.state, self.shared
        if shared.error is not None:
            return True
        if self.deadline_ns is not None and done > self.deadline_ns:
            return True
        if shared.done:
            st.ended_at = st.ended_at or st.k
            at_rest = not self.gen.moving and not self.dog.armed and not shared.braking
            if at_rest or (st.k - st.ended_at) * self.cycle_ns > self.settle_s * 1e9:
                return True
        return False
