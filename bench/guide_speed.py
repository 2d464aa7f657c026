"""Benchmark: per-frame solver and end-to-end guidance speed on a 10-minute 60 Hz push.

Prints a table and writes bench/results/guide_speed.json. The reference is a
straightforward per-frame numpy version of the same algorithm
(tests/guidance/reference.py, the oracle: its targets are compared with the compiled
solver's). End to end is wall and CPU time (the machine is shared: the 1-minute load
average before and after is reported). Run: .venv/bin/python bench/guide_speed.py
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.offline import run_offline
from hgcli.guidance.solver import GuidanceSolver
from hgcli.robot import load_robot
from tests.guidance.reference import reference
from tests.guidance.streams import frame_times, hands_from_points, riding_point

MINUTES = 10.0


def session(robot, seconds: float):
    n = int(seconds * 60)
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    t = np.arange(n) / 60.0
    wave = np.sin(2 * np.pi * t / 8.0)[:, None] * np.radians([20, -10, 15, 0, 0, 0])
    pts = riding_point(robot, q0 + wave, "link_3", np.array([0.05, 0.02, 0.0]), np.eye(4))
    off = (t % 30.0) > 27.0          # let go for 3 s every 30 s
    pts[off] += np.array([0.0, 0.0, 1.0])
    return q0, hands_from_points(frame_times(n), pts)


def main() -> None:
    robot = load_robot("kr5_arc")
    cfg = GuideConfig()
    q0, hands = session(robot, MINUTES * 60)
    n = len(hands)
    load_before = os.getloadavg()[0]
    GuidanceSolver(robot, np.eye(4), cfg, q0).run(hands.t_ns[:10], hands.position[:10],
                                                   hands.flags[:10])  # compile / load cache
    solver_s = []
    for _ in range(3):
        s = GuidanceSolver(robot, np.eye(4), cfg, q0)
        t0 = time.perf_counter()
        batch = s.run(hands.t_ns, hands.position, hands.flags)
        solver_s.append(time.perf_counter() - t0)
    e2e_s = []
    e2e_cpu = []
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_offline(robot, np.eye(4), cfg, hands, q0)
        e2e_s.append(time.perf_counter() - t0)
        e2e_cpu.append(time.process_time() - c0)
    ref_n = 2400
    t0 = time.perf_counter()
    ref = reference(robot, s.zones, cfg, q0, hands, ref_n)
    ref_s = time.perf_counter() - t0
    agree = float(np.max(np.abs(ref - batch.target[:ref_n])))
    rows = {
        "frames": n,
        "commands": len(res.t_ns),
        "solver_frames_per_s": n / float(np.median(solver_s)),
        "end_to_end_frames_per_s": n / float(np.median(e2e_s)),
        "end_to_end_s": float(np.median(e2e_s)),
        "end_to_end_cpu_s": float(np.median(e2e_cpu)),
        "end_to_end_frames_per_cpu_s": n / float(np.median(e2e_cpu)),
        "reference_frames_per_s": ref_n / ref_s,
        "reference_max_target_difference_rad": agree,
        "replans": res.replans,
        "rejected_plans": res.rejected_plans,
        "watchdog_stops": res.watchdog_stops,
        "load_average_1m_before": load_before,
        "load_average_1m_after": os.getloadavg()[0],
    }
    rows["solver_vs_reference"] = rows["solver_frames_per_s"] / rows["reference_frames_per_s"]
    rows["end_to_end_vs_reference"] = (rows["end_to_end_frames_per_s"]
                                       / rows["reference_frames_per_s"])
    for k, v in rows.items():
        print(f"{k:40s} {v:,.6g}" if isinstance(v, float) else f"{k:40s} {v}")
    out = Path(__file__).resolve().parent / "results" / "guide_speed.json"
    out.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
