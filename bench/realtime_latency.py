"""Soft real time: 60 Hz hands, 250 Hz commands, collision check on, for N minutes.

A simulated cell (`hgcli.sim.simulate`, drag-tool scenario: its spatial mesh, base pose
and seed joints) gets a long synthetic recording: the right hand holds the tool and moves
it along a slow Lissajous figure (10 cm, 8 cm and 5 cm amplitudes), always engaged, with a
short tracking dropout every 20 s. `run_realtime` replays it paced by the time stamps,
in real time unless `--pace` says otherwise (then the report says so), with the live MCAP
writer on. Reported: frame latency (arrival to target handed to the command loop, and to
the first command computed toward it), per-cycle compute time, late cycles, scheduling.

    .venv/bin/python bench/realtime_latency.py [--minutes 10] [--mode joint|ee]
        [--priority 10] [--pace 1]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.robot import load_robot
from hgcli.session.artifacts import Registration, load_ground_truth, save_registration
from hgcli.session.model import ALL_VALID, HandTrack, HeadTrack, Session
from hgcli.session.store import load_session, save_session
from hgcli.sim import simulate
from hgcli.sim.config import SimulateConfig

RESULTS = Path(__file__).resolve().parent / "results"


def long_session(out: Path, minutes: float) -> Path:
    cell = out.parent / "cell"
    simulate(replace(SimulateConfig(), scenario="drag-tool"), cell)
    base = load_session(cell)
    gt = load_ground_truth(cell)
    assert gt is not None
    robot = load_robot(base.manifest.robot)
    q0 = np.asarray(base.manifest.joints_at_seed)
    n = int(minutes * 60 * 60)
    t = np.round(np.arange(n) * 1e9 / 60.0).astype(np.int64)
    s = t * 1e-9
    tool = (gt.robot_base2world @ robot.fk(q0))[:3, 3]
    ramp = np.clip(s - 0.5, 0.0, 1.0)  # still at first: the engage frame makes no motion
    path = tool + ramp[:, None] * np.c_[0.10 * np.sin(0.21 * s), 0.08 * np.sin(0.13 * s),
                                        0.05 * np.sin(0.17 * s)]
    track = HandTrack.empty(n)
    pos, flags, ori = track.position.copy(), track.flags.copy(), track.orientation.copy()
    pos[:, 1] = path[:, None, :].astype(np.float32)
    flags[:, 1] = ALL_VALID
    ori[:, 1] = np.array([0, 0, 0, 1], np.float32)
    lost = (s % 20.0 > 10.0) & (s % 20.0 < 10.05)  # a 50 ms dropout every 20 s
    pos[lost, 1] = np.nan
    flags[lost, 1] = 0
    hands = HandTrack(t, pos, ori, np.full((n, 2, 26), 0.01, np.float32), flags)
    head = HeadTrack(t.copy(), np.zeros((n, 3), np.float32),
                     np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1)))
    save_session(Session(base.manifest, base.mesh, hands, head), out)
    save_registration(out, Registration(gt.robot_base2world, "ground truth", True))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--mode", default="joint", choices=("joint", "ee"))
    ap.add_argument("--priority", type=int, default=10)
    ap.add_argument("--pace", type=float, default=1.0)
    ap.add_argument("--name", default="realtime_latency")
    ap.add_argument("--no-collision", action="store_true",
                    help="leave collision awareness off (to see what it costs)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        session = long_session(Path(tmp) / "long", args.minutes)
        base = GuideConfig(mode=args.mode)
        cfg = replace(base, collision=replace(base.collision,
                                              enabled=not args.no_collision))
        opts = RealtimeOptions(speed=args.pace, mcap=Path(tmp) / "live.mcap",
                               priority=args.priority)
        started = time.perf_counter()
        res = run_realtime(session, cfg, opts)
        wall = time.perf_counter() - started
    rep = res.report
    out = {"minutes": args.minutes, "mode": args.mode, "pace": args.pace,
           "collision_check": not args.no_collision,
           "priority": args.priority, "wall_s_including_setup": wall,
           **{k: rep[k] for k in ("scheduling", "wall_s", "frames", "commands", "rate_hz",
                                  "frame_latency", "frame_wait", "frame_compute",
                                  "frame_collision_check",
                                  "frame_to_command_latency",
                                  "cycle_compute", "late_cycles", "late_share",
                                  "watchdog_stops", "mcap_messages", "safety")},
           "collision": rep.get("collision")}
    fl, fc, cc = rep["frame_latency"], rep["frame_to_command_latency"], rep["cycle_compute"]
    print("| measure | median | p99 | p99.9 | max |")
    print("|---|---|---|---|---|")
    for name, d in (("frame latency, arrival to target (us)", fl),
                    ("  of which waiting to start (us)", rep["frame_wait"]),
                    ("  of which computing (us)", rep["frame_compute"]),
                    ("    of which the collision check (us)", rep["frame_collision_check"]),
                    ("arrival to first command (us)", fc),
                    ("command cycle compute (us)", cc)):
        print(f"| {name} | {d['median_us']:.0f} | {d['p99_us']:.0f} | {d['p999_us']:.0f} | "
              f"{d['max_us']:.0f} |")
    print(f"late cycles: {rep['late_cycles']} of {rep['commands']} "
          f"({100 * rep['late_share']:.3f} %), scheduling {rep['scheduling']}, pace "
          f"{args.pace}x, {rep['wall_s']:.0f} s wall")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
