"""A live stream keeps its footing: hostile lines, clock jumps, floods and crashes.

Each case was found by a hostile test of ``guide --stream``: a line of 60,000 ``[`` that
used to exhaust the stack, one frame stamped three hours ahead that used to make every
later frame "out of order", a UDP flood that built seconds of backlog, and an error that
used to lose the commands already sent. The fuzz test feeds more than 10,000 lines of
mutated frames and garbage per run and checks the parser never raises and never yields a
tracked value that is not finite.
"""

from __future__ import annotations

import json
import socket
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.guidance import stream as stream_mod
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.guidance.stream import MAX_ABS_T_NS, MAX_COORDINATE_M, StreamParser
from hgcli.guidance.stream_input import END, LineQueue
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_trajectory
from hgcli.session.model import HAND_JOINTS, ORIENTATION_VALID, POSITION_VALID

from .beyond_sessions import HOME, times, tool_push, track, write

KR5 = load_robot("kr5_arc")
HEADER = json.dumps({"format": "hgcli-hands", "version": 1, "units": "m", "frame": "rep103"})
P = [0.5, 0.1, 1.0]


def frame(t_ns: int, p: list[float] = P) -> str:
    return json.dumps({"t_ns": t_ns, "right": {"position": [p] * 26}})


@pytest.fixture(scope="module")
def drag_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    t, right = tool_push(KR5, 1.0, np.array([0.0, 0.08, 0.0]), still_s=0.3)
    return write(tmp_path_factory.mktemp("footing") / "s", KR5, track(t, right), HOME)


# ---- nesting ------------------------------------------------------------------------------
@pytest.mark.parametrize("line", ["[" * 60_000, "{\"t_ns\": 1, \"right\": " + "[" * 60_000,
                                  "{\"a\":" * 30_000 + "1" + "}" * 30_000])
def test_a_deeply_nested_line_is_one_malformed_line(line: str) -> None:
    parser = StreamParser(max_rate_hz=0)
    assert parser.feed(HEADER) is None
    assert parser.feed(frame(1)) is not None
    assert parser.feed(line) is None
    assert parser.stats.malformed == 1
    assert parser.feed(frame(2)) is not None


def test_brackets_inside_strings_do_not_count_as_nesting() -> None:
    parser = StreamParser(max_rate_hz=0)
    line = json.dumps({"t_ns": 5, "note": "[" * 100, "right": {"position": [P] * 26}})
    assert parser.feed(line) is not None


def test_the_nested_line_on_a_stream_leaves_guidance_running(drag_session: Path,
                                                              tmp_path: Path) -> None:
    t, right = tool_push(KR5, 0.6, np.array([0.0, 0.05, 0.0]), still_s=0.1)
    lines = [HEADER] + [frame(int(tt), list(map(float, p)))
                        for tt, p in zip(t, right, strict=True)]
    lines.insert(10, "[" * 60_000)
    path = tmp_path / "hands.jsonl"
    path.write_text("\n".join(lines) + "\n")
    res = CliRunner().invoke(app, ["guide", str(drag_session), "--stream", str(path),
                                   "--json", "--mode", "ee", "--speed", "4"])
    assert res.exit_code == 0, res.output
    st_ = json.loads(res.stdout)["stream"]
    assert st_["malformed"] == 1 and st_["frames"] == len(lines) - 2
    assert len(load_trajectory(drag_session).t_ns) > 0


# ---- time jumps ---------------------------------------------------------------------------
def test_one_far_future_frame_does_not_poison_the_stream() -> None:
    parser = StreamParser(max_rate_hz=0)
    period = 16_666_667
    got = []
    for k in range(120):
        t = k * period
        if k == 30:
            got.append(parser.feed(frame(t + 3 * 3600 * 10**9), arrival_ns=t + 1000))
        got.append(parser.feed(frame(t), arrival_ns=t))
    frames = [f for f in got if f is not None]
    assert len(frames) == 120   # every real frame, before and after the bad one
    assert parser.stats.time_jumps == 1 and parser.stats.out_of_order == 0
    assert max(f.t_ns for f in frames) == 119 * period


def test_a_real_pause_of_the_sender_is_not_a_jump() -> None:
    parser = StreamParser(max_rate_hz=0)
    assert parser.feed(frame(0), arrival_ns=0) is not None
    ten_s = 10 * 10**9
    assert parser.feed(frame(ten_s), arrival_ns=ten_s + 5_000_000) is not None
    assert parser.stats.time_jumps == 0


def test_a_far_future_first_frame_does_not_hold_the_stream_back() -> None:
    parser = StreamParser(max_rate_hz=0)
    period = 16_666_667
    bad = parser.feed(frame(3 * 3600 * 10**9), arrival_ns=0)
    assert bad is not None and bad.first          # held back: nothing confirmed it yet
    got = [parser.feed(frame(k * period), arrival_ns=k * period) for k in range(1, 121)]
    assert all(f is not None for f in got)
    assert [f.first for f in got[:2]] == [True, False]   # the stream starts again at 1
    assert parser.stats.time_jumps == 1 and parser.stats.out_of_order == 0
    assert parser.stats.frames == 120


def _guide_stream(session: Path, path: Path) -> tuple[int, dict[str, object], float]:
    """(exit code, the report's stream counts, wall seconds) of a paced ``guide --stream``
    (4 times real time; --duration 40 s bounds a run that would sleep through a jump)."""
    started = time.perf_counter()
    res = CliRunner().invoke(app, ["guide", str(session), "--stream", str(path), "--json",
                                   "--mode", "ee", "--speed", "4", "--duration", "40"])
    wall = time.perf_counter() - started
    report = json.loads(res.stdout[res.stdout.index("{"):]) if "{" in res.stdout else {}
    return res.exit_code, report.get("stream", {}), wall


def _push_lines(shift: dict[int, int]) -> list[str]:
    """The header and a 0.6 s push, frame k stamped ``shift.get(k, 0)`` ns later."""
    t, right = tool_push(KR5, 0.6, np.array([0.0, 0.05, 0.0]), still_s=0.1)
    return [HEADER] + [frame(int(tt) + shift.get(k, 0), list(map(float, p)))
                       for k, (tt, p) in enumerate(zip(t, right, strict=True))]


FIVE_HOURS_NS = 5 * 3600 * 10**9


@pytest.mark.parametrize("where", ["first", "middle"])
def test_a_paced_file_skips_a_far_jump_in_bounded_time(drag_session: Path, tmp_path: Path,
                                                       where: str) -> None:
    """One frame stamped 5 h ahead, first or in the middle: the paced reader used to
    sleep until it was due (here: until --duration), or, first, drop every later frame."""
    lines = _push_lines({0 if where == "first" else 15: FIVE_HOURS_NS})
    path = tmp_path / "hands.jsonl"
    path.write_text("\n".join(lines) + "\n")
    code, st_, wall = _guide_stream(drag_session, path)
    assert code == 0, st_
    assert st_["time_jumps"] == 1 and st_["frames"] == len(lines) - 2
    assert st_["out_of_order"] == 0
    assert any("1.8e+04 s" in w for w in st_["warnings"]), st_["warnings"]
    assert wall < 20.0   # 0.15 s of stream at 4x, warm-up and settling; not 40 s


def test_a_paced_file_whose_clock_moves_on_by_hours_ends_in_bounded_time(
        drag_session: Path, tmp_path: Path) -> None:
    lines = _push_lines(dict.fromkeys(range(20, 36), FIVE_HOURS_NS))
    path = tmp_path / "hands.jsonl"
    path.write_text("\n".join(lines) + "\n")
    _, st_, wall = _guide_stream(drag_session, path)
    assert st_["time_jumps"] == 16 and st_["frames"] == 20   # each later frame skipped
    assert wall < 20.0


# ---- the queue ----------------------------------------------------------------------------
def test_the_live_queue_drops_the_oldest_and_keeps_the_header() -> None:
    q = LineQueue(maxlen=4)
    q.put((1, "# units: m"))
    q.put((2, "t_s,right_wrist_x"))
    for k in range(100):
        q.put((10 + k, f"row {k}"))
    q.put(END)
    got = []
    while q.qsize():
        got.append(q.get(timeout=0.1))
    assert got[:2] == [(1, "# units: m"), (2, "t_s,right_wrist_x")]
    assert [line for _, line in got[2:-1]] == ["row 97", "row 98", "row 99"]
    assert got[-1] == END and q.stats.queue_dropped == 97


def test_a_line_older_than_the_watchdog_time_is_never_handed_on() -> None:
    q = LineQueue(maxlen=8, max_age_ns=50_000_000)
    q.put((0, "header"))
    q.put((time.perf_counter_ns() - 200_000_000, "stale"))
    q.put((time.perf_counter_ns(), "fresh"))
    assert q.get(timeout=0.1)[1] == "header"
    assert q.get(timeout=0.1)[1] == "fresh"
    assert q.stats.stale == 1


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_udp_flood_keeps_frame_latency_under_the_watchdog_time(drag_session: Path) -> None:
    """200 extra frames for each real one: what is acted on is never older than 0.1 s,
    and the run ends soon after the sender stops (no backlog of seconds)."""
    port = _free_port()
    cfg = GuideConfig(mode="ee", watchdog_s=0.1)
    opts = RealtimeOptions(source=f"udp://127.0.0.1:{port}", duration_s=30.0,
                           idle_timeout_s=0.3)
    out: dict[str, object] = {}
    ready = threading.Event()

    def run() -> None:
        out["res"] = run_realtime(drag_session, cfg, opts, on_ready=lambda _: ready.set())

    n_real, extra = 60, 200
    t = times(n_real * (extra + 1), 60.0 * (extra + 1))
    right = np.tile(KR5.fk(HOME)[:3, 3], (len(t), 1))
    lines = [frame(int(tt), list(map(float, p))) for tt, p in zip(t, right, strict=True)]
    runner = threading.Thread(target=run)
    runner.start()
    assert ready.wait(timeout=60), "the real-time loop did not come up"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto((HEADER + "\n").encode(), ("127.0.0.1", port))
        start = time.perf_counter()
        for k in range(n_real):
            for line in lines[k * (extra + 1):(k + 1) * (extra + 1)]:
                tx.sendto(line.encode(), ("127.0.0.1", port))
            while time.perf_counter() < start + (k + 1) / 60.0:
                time.sleep(0.0005)
        sent_at = time.perf_counter()
    runner.join(timeout=60)
    ended_after = time.perf_counter() - sent_at
    report = out["res"].report  # type: ignore[attr-defined]
    lat = report["frame_latency"]
    assert lat["count"] > 0
    assert lat["max_us"] < cfg.watchdog_s * 1e6, lat
    assert ended_after < 3.0   # idle timeout 0.3 s + settling; a backlog took 20 s
    st_ = report["stream"]
    assert st_["queue_dropped"] + st_["stale"] + st_["rate_limited"] > 0


def test_a_live_stream_whose_first_frame_is_hours_ahead_still_guides(drag_session: Path
                                                                    ) -> None:
    """Over UDP, paced by the sender: the +3 h first frame used to make every later frame
    "out of order"; now the stream starts again at the second frame."""
    port = _free_port()
    opts = RealtimeOptions(source=f"udp://127.0.0.1:{port}", duration_s=30.0,
                           idle_timeout_s=0.3)
    out: dict[str, object] = {}
    ready = threading.Event()

    def run() -> None:
        out["res"] = run_realtime(drag_session, GuideConfig(mode="ee"), opts,
                                  on_ready=lambda _: ready.set())

    t, right = tool_push(KR5, 0.6, np.array([0.0, 0.05, 0.0]), still_s=0.1)
    lines = [frame(int(tt), list(map(float, p))) for tt, p in zip(t, right, strict=True)]
    runner = threading.Thread(target=run)
    runner.start()
    assert ready.wait(timeout=60), "the real-time loop did not come up"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto((HEADER + "\n").encode(), ("127.0.0.1", port))
        tx.sendto(frame(3 * 3600 * 10**9).encode(), ("127.0.0.1", port))
        start = time.perf_counter()
        for k, line in enumerate(lines):
            while time.perf_counter() < start + (k + 1) / 60.0:
                time.sleep(0.0005)
            tx.sendto(line.encode(), ("127.0.0.1", port))
    runner.join(timeout=60)
    res = out["res"]
    st_ = res.report["stream"]  # type: ignore[attr-defined]
    assert st_["time_jumps"] == 1 and st_["out_of_order"] == 0
    assert st_["frames"] >= len(lines) - 2    # a frame or two may go stale under load
    traj = res.trajectory  # type: ignore[attr-defined]
    assert len(traj.frame_t_ns) >= len(lines) - 2
    assert int(traj.frame_t_ns.max()) < 10**9   # the session's clock, not the +3 h one


# ---- whatever ends the run, what was commanded is saved ------------------------------------
def test_the_commands_sent_are_saved_when_the_stream_breaks(drag_session: Path,
                                                            tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    traj = drag_session / "trajectory.toml"
    traj.unlink(missing_ok=True)
    real_feed = StreamParser.feed

    def feed(self: StreamParser, line: str, arrival_ns: int | None = None) -> object:
        if line.strip() == "BOOM":
            raise RuntimeError("a fault nobody foresaw")
        return real_feed(self, line, arrival_ns)

    monkeypatch.setattr(stream_mod.StreamParser, "feed", feed)
    t, right = tool_push(KR5, 0.6, np.array([0.0, 0.05, 0.0]), still_s=0.1)
    lines = [HEADER] + [frame(int(tt), list(map(float, p)))
                        for tt, p in zip(t, right, strict=True)]
    lines.insert(20, "BOOM")
    path = tmp_path / "hands.jsonl"
    path.write_text("\n".join(lines) + "\n")
    res = CliRunner().invoke(app, ["guide", str(drag_session), "--stream", str(path),
                                   "--mode", "ee", "--speed", "4"])
    assert res.exit_code == 1
    out = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(out) == 1 and "a fault nobody foresaw" in out[0], res.output
    assert "commands sent are saved" in out[0]
    saved = load_trajectory(drag_session)
    assert len(saved.t_ns) > 0 and len(saved.frame_t_ns) >= 18


# ---- fuzz ---------------------------------------------------------------------------------
_NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
                    st.sampled_from([1e308, -1e308, 5e-324, 0.0]))
_JSONABLE = st.recursive(st.one_of(st.none(), st.booleans(), _NUMBER, st.text(max_size=8)),
                         lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                st.dictionaries(st.text(max_size=6), kids,
                                                                max_size=4)),
                         max_leaves=6)


def _mutated_frame(t: int, joint: int, value: object, field: str) -> str:
    pos: list[object] = [list(P) for _ in range(26)]
    hand: dict[str, object] = {"position": pos,
                               "orientation": [[0.0, 0.0, 0.0, 1.0]] * 26}
    if field == "position":
        pos[joint] = [value, 0.2, 1.0]
    elif field == "orientation":
        hand["orientation"] = [[value, 0.0, 0.0, 1.0]] * 26
    elif field == "joint":
        pos[joint] = value
    elif field == "hand":
        return json.dumps({"t_ns": t, "right": value})
    elif field == "t_s":
        return json.dumps({"t_s": value, "right": hand})
    return json.dumps({"t_ns": t, "right": hand, "left": None})


_JSON_LINE = st.one_of(
    st.builds(_mutated_frame, st.integers(-(2**70), 2**70), st.integers(0, 25), _JSONABLE,
              st.sampled_from(["position", "orientation", "joint", "hand", "t_s", "none"])),
    st.builds(_mutated_frame, st.integers(0, 10**12), st.integers(0, 25), _NUMBER,
              st.sampled_from(["position", "orientation", "t_s"])),
    st.builds(lambda d, c: c * d, st.integers(1, 70_000), st.sampled_from(["[", "{", "[{\"a\":"])),
    st.builds(lambda d, k: frame(k)[:d], st.integers(0, 400), st.integers(0, 10**12)),
    st.builds(lambda u, f: json.dumps({"format": "hgcli-hands", "units": u, "frame": f}),
              st.text(max_size=4), st.text(max_size=6)),
    _JSONABLE.map(json.dumps),
    st.text(max_size=80),
)
_CSV_HEADER = ",".join(["t_s"] + [f"right_{j}_{f}" for j in HAND_JOINTS for f in "xyz"])
_CSV_ROW = [0.0, *(P * 26)]


def _mutated_row(t: object, col: int, value: str, cut: int) -> str:
    cells = [repr(v) for v in _CSV_ROW]
    cells[0] = str(t)
    cells[col] = value
    return ",".join(cells)[: cut or None]


_CSV_LINE = st.one_of(
    st.builds(_mutated_row, st.one_of(_NUMBER, st.text(max_size=5)), st.integers(1, 78),
              st.one_of(_NUMBER.map(str), st.text(max_size=6)), st.just(0)),
    st.builds(_mutated_row, st.floats(0, 1e6), st.integers(0, 78), _NUMBER.map(str),
              st.integers(0, 800)),
    st.text(max_size=60),
)


def _check(parser: StreamParser, lines: list[str], arrivals: list[int] | None) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning is a failure too
        for k, line in enumerate(lines):
            got = parser.feed(line, arrivals[k] if arrivals else None)
            if got is None:
                continue
            assert isinstance(got.t_ns, int) and abs(got.t_ns) < MAX_ABS_T_NS
            pv = (got.flags & POSITION_VALID).astype(bool)
            qv = (got.flags & ORIENTATION_VALID).astype(bool)
            assert np.all(np.isfinite(got.position[pv]))
            assert np.all(np.abs(got.position[pv]) <= MAX_COORDINATE_M * 2)
            assert np.all(np.isfinite(got.orientation[qv]))
            assert not np.any(got.flags[~pv] & POSITION_VALID)


def test_fuzz_the_stream_parser_never_raises_nor_yields_non_finite_values() -> None:
    """Each drawn line is followed by a good frame, as a live stream would continue."""
    seen = [0]

    @settings(max_examples=100, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.booleans(), st.booleans(), st.data())
    def run(as_json: bool, clocked: bool, data: st.DataObject) -> None:
        drawn = data.draw(st.lists(_JSON_LINE if as_json else _CSV_LINE, min_size=50,
                                   max_size=65))
        good = (frame if as_json else (lambda t: _mutated_row(t * 1e-9, 1, "0.5", 0)))
        lines = [x for k, line in enumerate(drawn) for x in (line, good(k * 16_666_667))]
        header = [HEADER] if as_json else ["# units: m", "# frame: rep103", _CSV_HEADER]
        arrivals = [k * 8_333_333 for k in range(len(lines))] if clocked else None
        parser = StreamParser(max_rate_hz=0 if clocked else 240.0)
        for h in header:
            parser.feed(h)
        _check(parser, lines, arrivals)
        seen[0] += len(lines)

    run()
    assert seen[0] >= 10_000
