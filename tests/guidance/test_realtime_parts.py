"""The real-time loop's parts, each run on the test's own thread (no workers, no sleeps).

The frame worker is fed a shipped session's frames one by one and must give the offline
solver's targets; the command loop is driven cycle by cycle on a clock the test steps,
and must follow a target, stop on a stalled stream when the watchdog says so, and end
when the input ended and the robot rests; the sources yield what their input holds.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime_clock import TimerClock
from hgcli.guidance.realtime_loop import (
    OUTPUT_BATCH,
    CommandLoop,
    FrameWorker,
    OutputWorker,
    Records,
    Shared,
)
from hgcli.guidance.realtime_sources import HandFrame, LineStream, Origin, SessionReplay
from hgcli.guidance.setup import GuideInputs, load_inputs
from hgcli.guidance.solver import ST_OK
from hgcli.guidance.trajectory import CommandGenerator
from hgcli.guidance.watchdog import Watchdog
from hgcli.robot.model import F64
from hgcli.session.artifacts import load_ground_truth
from tests.guidance.test_shipped_trajectories import SESSIONS

PUSH = SESSIONS / "kr5_push_a1"
CFG = GuideConfig()


class SteppedClock:
    """A cycle clock the test steps: cycle k is due at k T, never waited for, never late;
    it keeps what it was handed."""

    plan_ahead = 0

    def __init__(self, cycle_ns: int) -> None:
        self.cycle_ns = cycle_ns
        self.delivered: list[tuple[int, F64]] = []

    def start(self, start_ns: int) -> None:
        return None

    def wait(self, k: int) -> int:
        return k * self.cycle_ns

    def deliver(self, k: int, position: F64, velocity: F64, acceleration: F64,
                ahead: F64 | None) -> None:
        self.delivered.append((k, position.copy()))

    def take_over(self, k: int) -> F64 | None:
        return None

    def is_late(self, due_ns: int, done_ns: int) -> bool:
        return False


def _inputs() -> GuideInputs:
    gt = load_ground_truth(PUSH)
    assert gt is not None
    return load_inputs(PUSH, CFG, base2world=gt.robot_base2world, mmap=False)


def _loop(inp: GuideInputs, shared: Shared, records: Records,
          clock: SteppedClock) -> CommandLoop:
    origin = Origin()
    origin.set(0, 0)
    gen = CommandGenerator(inp.model, CFG, inp.q0, inp.solver.zones)
    return CommandLoop(gen, Watchdog(CFG.watchdog_s), None, CFG, clock, origin, shared,
                       records, OutputWorker(None, None), settle_s=5.0, deadline_ns=None)


def test_the_frame_worker_gives_the_offline_solvers_targets() -> None:
    inp = _inputs()
    hands = inp.session.hands
    reference = _inputs().solver.run(hands.t_ns, hands.position, hands.flags,
                                     hands.orientation)
    shared, records = Shared(), Records(inp.model.dof)
    worker = FrameWorker(inp.solver, None, None, CFG.gain, inp.q0, shared, records)
    for i in range(len(hands)):
        worker.process(HandFrame(int(hands.t_ns[i]), 1000 + i, hands.position[i],
                                 hands.flags[i], hands.orientation[i]))
    n = inp.model.dof
    rows = records.frames.view()
    np.testing.assert_array_equal(rows[:, 0], hands.t_ns)
    np.testing.assert_array_equal(rows[:, 2:2 + n], reference.target)
    np.testing.assert_array_equal(rows[:, 2 + n:], reference.link)
    assert [s for _, s in shared.statuses] == reference.status.tolist()
    # only a frame whose hand holds a link hands a target over: the newest such frame's
    held = np.flatnonzero(reference.status == ST_OK)
    assert held.size and shared.latest is not None and shared.latest[0] == held[-1]
    np.testing.assert_array_equal(shared.latest[1], reference.target[held[-1]])


def test_the_frame_worker_ignores_frames_while_braking_and_resets_after() -> None:
    inp = _inputs()
    hands = inp.session.hands
    shared, records = Shared(braking=True), Records(inp.model.dof)
    worker = FrameWorker(inp.solver, None, None, CFG.gain, inp.q0, shared, records)
    frame = HandFrame(int(hands.t_ns[0]), 0, hands.position[0], hands.flags[0],
                      hands.orientation[0])
    worker.process(frame)
    assert records.frames.n == 0 and shared.latest is None
    q_stop = inp.q0 + 0.1
    shared.braking, shared.reset_q = False, q_stop
    worker.process(frame)
    assert shared.reset_q is None and records.frames.n == 1
    np.testing.assert_array_equal(worker.solver.q, q_stop)


def test_the_command_loop_follows_a_target_and_ends_at_rest() -> None:
    inp = _inputs()
    shared, records = Shared(), Records(inp.model.dof)
    clock = SteppedClock(CFG.cycle_ns)
    loop = _loop(inp, shared, records, clock)
    target = inp.q0 + np.radians([5.0, 0, 0, 0, 0, 0])
    shared.latest = (0, target, 1.0, 0)
    shared.done = True        # the input has ended: the loop runs until the robot rests
    cycles = 0
    while not loop.finished(loop.cycle()):
        cycles += 1
        assert cycles < 2000
    assert records.commands.n == loop.state.k == len(clock.delivered)
    n = inp.model.dof
    final = records.commands.view()[-1, :n]
    np.testing.assert_allclose(final, target, atol=1e-9)
    assert [k for k, _ in clock.delivered] == list(range(loop.state.k))
    assert loop.state.late == 0 and loop.state.stops == []


def test_a_stalled_stream_is_stopped_by_the_watchdog_within_its_bound() -> None:
    inp = _inputs()
    shared, records = Shared(), Records(inp.model.dof)
    loop = _loop(inp, shared, records, SteppedClock(CFG.cycle_ns))
    far = inp.q0 + np.radians([30.0, 0, 0, 0, 0, 0])
    shared.latest = (0, far, 1.0, 0)
    shared.statuses.append((0, ST_OK))    # a hand holds a link at t = 0, then nothing
    timeout_cycles = round(CFG.watchdog_s * 1e9) // CFG.cycle_ns
    for _ in range(timeout_cycles + 1):
        loop.cycle()
    assert not any(e.kind == "watchdog_stop" for e in records.events)
    loop.cycle()          # the first cycle more than watchdog_s after the last frame
    stops = [e for e in records.events if e.kind == "watchdog_stop"]
    assert len(stops) == 1 and stops[0].t_ns == (timeout_cycles + 1) * CFG.cycle_ns
    assert shared.braking
    while loop.state.stops == []:
        loop.cycle()
        assert loop.state.k < 1000
    stop = loop.state.stops[0]
    assert stop["from_last_valid_frame_s"] <= stop["bound_s"]
    assert not shared.braking and shared.reset_q is not None
    n = inp.model.dof
    moved = records.commands.view()[-1, 0] - inp.q0[0]
    assert 0.0 < moved < np.radians(30.0)          # stopped short of the far target
    np.testing.assert_array_equal(records.commands.view()[-1, n:2 * n], 0.0)


def test_commands_go_to_the_output_worker_in_batches() -> None:
    inp = _inputs()
    shared, records = Shared(), Records(inp.model.dof)
    loop = _loop(inp, shared, records, SteppedClock(CFG.cycle_ns))
    sent: list[int] = []

    class Sink:
        messages = 0

        def write(self, t: object, p: F64, v: F64, a: F64) -> None:
            sent.append(len(p))

        def close(self) -> None:
            return None

    loop.outputs = OutputWorker(Sink(), None)  # type: ignore[arg-type]
    for _ in range(OUTPUT_BATCH * 2 + 5):
        loop.cycle()
    loop.flush()
    loop.outputs.queue.put(None)
    loop.outputs.run()
    assert sent == [OUTPUT_BATCH, OUTPUT_BATCH, 5]


def test_the_timer_clock_counts_a_cycle_late_only_after_its_slot() -> None:
    clock = TimerClock(4_000_000)
    clock.start(10**12)            # far in the future would sleep: ask only for the past
    clock.start(0)
    assert clock.wait(3) == 12_000_000
    assert not clock.is_late(12_000_000, 16_000_000)
    assert clock.is_late(12_000_000, 16_000_001)


def test_the_session_replay_yields_every_frame_on_its_schedule() -> None:
    inp = _inputs()
    hands = inp.session.hands
    replay = SessionReplay(hands, speed=100.0)
    origin = Origin()
    origin.set(0, int(replay.start_t_ns or 0))     # a due time in the past: no sleep
    frames = list(replay.frames(origin, threading.Event()))
    assert [f.t_ns for f in frames] == hands.t_ns.tolist()
    expected = ((hands.t_ns - hands.t_ns[0]) / 100.0).astype(np.int64)
    assert [f.arrival_ns for f in frames] == expected.tolist()


def test_a_line_stream_from_a_file_sets_the_origin_at_its_first_frame(
        tmp_path: Path) -> None:
    path = tmp_path / "hands.jsonl"
    lines = [json.dumps({"t_ns": 5_000_000 + 10_000_000 * i,
                         "right": {"position": [[0.5, 0.0, 0.4]] * 26}}) for i in range(4)]
    path.write_text("\n".join(["{broken", *lines]) + "\n")
    stream = LineStream(str(path), speed=100.0, idle_timeout_s=0.0, max_rate_hz=240.0,
                        max_age_s=0.1)
    stream.open()
    origin = Origin()
    try:
        frames = list(stream.frames(origin, threading.Event()))
    finally:
        stream.close()
    assert [f.t_ns for f in frames] == [5_000_000 + 10_000_000 * i for i in range(4)]
    assert origin.known and origin.t == 5_000_000
    assert [f.arrival_ns - origin.wall for f in frames] == [0, 100_000, 200_000, 300_000]
    stats = stream.stats()
    assert stats is not None and stats["malformed"] == 1 and stats["frames"] == 4


@pytest.mark.parametrize("source", ["session", "udp://127.0.0.1:0"])
def test_sources_name_what_they_read(source: str) -> None:
    from hgcli.guidance.realtime_sources import make_source

    src = make_source(source, _inputs().session.hands, speed=1.0, idle_timeout_s=0.0,
                      max_rate_hz=240.0, max_age_s=0.1)
    src.open()
    try:
        assert src.ready_line.startswith("ready: ")
        assert (src.start_t_ns is None) == (source != "session")
    finally:
        src.close()


def test_the_growing_tables_keep_every_row_across_their_chunks() -> None:
    """Rows added one by one read back whole, in any range, across chunk edges, while the
    first chunk stays where it was (adding never copies what is there)."""
    from hgcli.guidance.realtime_loop import Grow

    table = Grow(3, np.int64)
    first = table.chunks[0]
    want = np.arange(3 * (2 * Grow.CHUNK + 17), dtype=np.int64).reshape(-1, 3)
    for row in want:
        table.add(row)
    assert table.chunks[0] is first and len(table.chunks) == 3
    assert np.array_equal(table.view(), want)
    for start, stop in [(0, 1), (Grow.CHUNK - 2, Grow.CHUNK + 3), (5, 2 * Grow.CHUNK + 17),
                        (2 * Grow.CHUNK, 2 * Grow.CHUNK + 40), (7, 7)]:
        assert np.array_equal(table.rows(start, stop), want[start:stop])
