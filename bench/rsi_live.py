"""Live guidance over RSI: a replayed session guided on rsi-sim's clock, for N minutes.

The 60 Hz recording of bench/realtime_latency.py (the right hand dragging the tool along a
slow Lissajous figure, a 50 ms dropout every 20 s) is replayed in real time into
``run_realtime`` with the RSI clock: ``hgcli rsi-sim`` in its own process (SCHED_FIFO 20,
lag-free, Timeout high so a loaded run is measured to its end, stopping 3 s after the
guidance) sends a packet every 4 ms and the PC answers each one from commands computed
ahead; the AXISCORR window is opened to ±350 deg, so only the joint limits bound the
drag. Reported: the answer time (receive to send, on the PC), the late answers the simulated
robot counted (an answer not in by the next cycle, judged by the kernel's arrival stamp),
and the parse + reply time of the protocol alone; from the simulator's side, how late its
own packets went out and the round trip (a late answer after a packet sent over 1 ms late
is the simulator's delay, counted apart); the times the guidance was held up and the robot
went on along the plan ahead; and the CPU time the virtual machine's host took meanwhile
(steal, from /proc/stat), sampled every 20 ms by bench/steal_sampler.py in a process of its
own, so that each late answer can be set against the steal around it. ``--load N`` runs N
busy processes alongside (a competing CPU load).

    .venv/bin/python bench/rsi_live.py [--minutes 10] [--load 0] [--priority 10]
        [--name rsi_live]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from realtime_latency import long_session

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.live.rsi.drive import DriveOptions
from hgcli.live.rsi.endpoint import EndpointOptions
from hgcli.live.rsi.guide_link import RsiClock
from hgcli.live.rsi.protocol import build_rob, parse_rob, sen_template
from hgcli.session.store import load_manifest

RESULTS = Path(__file__).resolve().parent / "results"


def protocol_us(count: int = 20000) -> dict[str, float]:
    """Parse a full <Rob> packet and build its answer: wall and CPU time per packet."""
    packet = build_rob([0.1, -90.2, 90.3, 0.4, 90.5, 0.6], [0, -90, 90, 0, 90, 0], 3,
                       4208123456, (445.1, 0.2, 900.3, 0.4, 90.5, 0.6))
    template = sen_template()
    wall, cpu = time.perf_counter_ns(), time.thread_time_ns()
    for _ in range(count):
        p = parse_rob(packet)
        assert p.aipos is not None
        template % (*p.aipos, p.ipoc)
    return {"packet_bytes": len(packet),
            "wall_us": (time.perf_counter_ns() - wall) / count / 1e3,
            "cpu_us": (time.thread_time_ns() - cpu) / count / 1e3}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def robot_late(sim: dict[str, Any]) -> int:
    """Late answers while the PC was answering (the end, when it stops, is not counted)."""
    answered = np.flatnonzero(sim["answered"])
    if len(answered) == 0:
        return 0
    span = slice(int(answered[0]), int(answered[-1]) + 1)
    return int(np.count_nonzero(sim["sent"][span] & ~sim["answered"][span]))


def robot_side(sim: dict[str, Any]) -> dict[str, Any]:
    """What the simulated robot saw while the PC answered: how late its own packets went
    out (from the cycle's start) and the round trip to the answer's kernel arrival stamp,
    in microseconds, and the late answers whose packet itself went out over 1 ms late
    (the simulator's delay, not the PC's)."""
    answered = np.flatnonzero(sim["answered"])
    if len(answered) == 0 or "send_ns" not in sim:
        return {}
    span = slice(int(answered[0]), int(answered[-1]) + 1)
    send = sim["send_ns"][span] / 1e3
    trip = sim["round_trip_ns"][span] / 1e3
    late = sim["sent"][span] & ~sim["answered"][span]

    def pct(v: Any) -> dict[str, float]:
        return {"median_us": float(np.median(v)), "p99_us": float(np.percentile(v, 99)),
                "p999_us": float(np.percentile(v, 99.9)), "max_us": float(np.max(v))}

    return {"send_offset": pct(send[send >= 0]), "round_trip": pct(trip[trip >= 0]),
            "late_after_a_late_send": int(np.count_nonzero(late & (send > 1000.0)))}


def load_steal(path: Path) -> dict[str, Any] | None:
    """The steal sampler's samples, or None where it could not sample (no /proc/stat)."""
    try:
        with np.load(path) as npz:
            return {k: npz[k] for k in npz.files}
    except OSError:
        return None


def stolen_s(steal: dict[str, Any] | None) -> float | None:
    """CPU time the virtual machine's host took from this machine's cores over the run."""
    if steal is None or len(steal["t_ns"]) < 2:
        return None
    total = steal["steal_ticks"].sum(axis=1)
    return float(total[-1] - total[0]) / os.sysconf("SC_CLK_TCK")


def late_against_steal(sim: dict[str, Any], steal: dict[str, Any],
                       before_ms: float = 40.0, after_ms: float = 30.0) -> dict[str, Any]:
    """How many of the robot's late answers had host steal near them, against how many of
    all cycles did: steal counted from ``before_ms`` before a cycle's start to ``after_ms``
    after it (the answer is due 4 ms in; the sampler, woken every 20 ms, may itself be held
    up, and /proc/stat counts in 10 ms ticks). If late answers come with steal far more
    often than cycles do, the host's stealing is what makes them late. The same for the
    answers in time whose round trip took over 1 ms."""
    answered = np.flatnonzero(sim["answered"])
    if len(answered) == 0 or "start_ns" not in sim or len(steal["t_ns"]) < 2:
        return {}
    span = slice(int(answered[0]), int(answered[-1]) + 1)
    starts = int(sim["start_ns"]) + sim["t_ns"][span]
    late = sim["sent"][span] & ~sim["answered"][span]
    t = steal["t_ns"]
    total = steal["steal_ticks"].sum(axis=1)
    first = np.clip(np.searchsorted(t, starts - before_ms * 1e6, "right") - 1, 0, len(t) - 1)
    last = np.clip(np.searchsorted(t, starts + after_ms * 1e6, "left"), 0, len(t) - 1)
    near = (total[last] - total[first]) > 0
    slow = sim["round_trip_ns"][span] > 1_000_000
    return {"window_ms": [-before_ms, after_ms],
            "late": int(np.count_nonzero(late)),
            "late_with_steal_near": int(np.count_nonzero(late & near)),
            "late_without_steal_near": int(np.count_nonzero(late & ~near)),
            "round_trips_over_1ms": int(np.count_nonzero(slow)),
            "round_trips_over_1ms_with_steal_near": int(np.count_nonzero(slow & near)),
            "cycles": len(starts), "cycles_with_steal_near": int(np.count_nonzero(near))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--load", type=int, default=0, help="busy processes alongside")
    ap.add_argument("--priority", type=int, default=10)
    ap.add_argument("--name", default="rsi_live")
    args = ap.parse_args()
    proto = protocol_us()
    steal_out = Path(tempfile.mkdtemp()) / "steal.npz"
    sampler = subprocess.Popen([sys.executable, str(Path(__file__).with_name("steal_sampler.py")),
                                str(steal_out)])
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.load)]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            session = long_session(Path(tmp) / "long", args.minutes)
            seed = np.degrees(load_manifest(session).joints_at_seed)
            port = free_port()
            sim_out = Path(tmp) / "sim.npz"
            sim = subprocess.Popen(
                [sys.executable, "-m", "hgcli", "rsi-sim", "--target", f"127.0.0.1:{port}",
                 "--start", ",".join(f"{v:.6f}" for v in seed), "--timeout", "1000000",
                 "--duration", f"{args.minutes * 60.0 + 3.0:.1f}",
                 "--corr-limits", "350", "--priority", "20", "--connect-timeout", "600",
                 "--out", str(sim_out),
                 "--json"], stdout=subprocess.PIPE, text=True)
            link = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port),
                                priority=args.priority, hold_cycles=5,
                                corr_limits_deg=(350.0,))
            opts = RealtimeOptions(priority=args.priority, duration_s=args.minutes * 60.0)
            started = time.perf_counter()
            res = run_realtime(session, GuideConfig(), opts,
                               make_clock=lambda robot, zones: RsiClock(robot, zones, link))
            wall = time.perf_counter() - started
            sim.wait(timeout=600)
            with np.load(sim_out) as npz:
                simulated = {k: npz[k] for k in npz.files}
    finally:
        for p in busy:
            p.kill()
            p.wait()
        sampler.terminate()
        sampler.wait(timeout=10)
    steal = load_steal(steal_out)
    shutil.rmtree(steal_out.parent, ignore_errors=True)
    rep = res.report
    rsi = rep["rsi"]
    late = robot_late(simulated)
    out = {"minutes": args.minutes, "competing_processes": args.load,
           "sim_end": str(simulated["reason"]),
           "priority": args.priority, "load_average_1min": os.getloadavg()[0],
           "host_stole_s": stolen_s(steal),
           "wall_s_including_setup": wall, "protocol_parse_and_reply": proto,
           "answer_time": rsi["answer_time"], "cycles": rsi["cycles"],
           "robot_late_answers": late, "slow_answers_over_cycle": rsi["slow_answers"],
           "robot_side": robot_side(simulated),
           "late_against_steal": late_against_steal(simulated, steal) if steal else {},
           "rsi_fault": rsi["fault"], "rsi_end": rsi["reason"],
           "guidance_wall_s": rep["wall_s"],
           "guidance_caught_up": rsi.get("guidance_caught_up"),
           "guidance_longest_away_ms": rsi.get("guidance_longest_away_ms"),
           "held_up": rsi.get("held_up"), "guidance_took_over": rsi.get("guidance_took_over"),
           "rsi_events": [e for e in rsi["events"] if e["kind"] != "at_rest"][:20],
           "link": {k: v for k, v in rsi["link"].items()
                                               if k != "warnings"},
           "frames": rep["frames"], "commands": rep["commands"], "safety": rep["safety"],
           "loop_late_cycles": rep["late_cycles"], "scheduling": rep["scheduling"]}
    at = rsi["answer_time"]
    print(f"parse + reply: {proto['wall_us']:.1f} us wall, {proto['cpu_us']:.1f} us CPU")
    print(f"answer time: median {at['median_us']:.0f} us, p99 {at['p99_us']:.0f} us, p99.9 "
          f"{at['p999_us']:.0f} us, max {at['max_us']:.0f} us over {rsi['cycles']} cycles")
    print(f"late answers counted by the robot: {late}; fault: {rsi['fault']}; load average "
          f"{out['load_average_1min']:.1f}, {args.load} competing processes")
    side = out["robot_side"]
    if side:
        print(f"robot side: packets out p99 {side['send_offset']['p99_us']:.0f} us after the "
              f"cycle's start, round trip p99 {side['round_trip']['p99_us']:.0f} us; "
              f"{side['late_after_a_late_send']} late answers followed a late packet")
    against = out["late_against_steal"]
    if against:
        share = against["cycles_with_steal_near"] / max(against["cycles"], 1)
        print(f"host steal near {against['late_with_steal_near']} of {against['late']} late "
              f"answers, and near {100 * share:.1f} % of all cycles "
              f"({against['late_without_steal_near']} late answers with none near); near "
              f"{against['round_trips_over_1ms_with_steal_near']} of "
              f"{against['round_trips_over_1ms']} round trips over 1 ms")
    print(f"guidance held up {out['held_up']['times']} times ({out['held_up']['cycles']} cycles "
          f"on the plan ahead), took over {out['guidance_took_over']} times; longest away "
          f"{out['guidance_longest_away_ms']:.1f} ms")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
