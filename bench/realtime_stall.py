"""A hand stream that stops in the middle of a drag: time from the last frame to rest.

A UDP sender on 127.0.0.1 streams JSON lines at 60 Hz: the right hand holds the tool and
drags it at a given speed, then the sender goes silent (no end of stream, as when a
headset freezes). `run_realtime` (end-effector drag) must bring the robot to rest within
the watchdog time plus the braking time (the command generator's bound for the robot's
limits). Measured per trial: time from the last valid frame to the first command at
rest, against that bound.

    .venv/bin/python bench/realtime_stall.py [--priority 10]
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.robot import load_robot
from hgcli.session.artifacts import Registration, save_registration
from hgcli.session.model import HandTrack, HeadTrack, Manifest, Session, SpatialMesh
from hgcli.session.store import save_session

RESULTS = Path(__file__).resolve().parent / "results" / "realtime_stall.json"
HOME = np.radians([0.0, -90.0, 90.0, 0.0, 45.0, 0.0])
HEADER = json.dumps({"format": "hgcli-hands", "version": 1, "units": "m", "frame": "rep103"})


def session(out: Path) -> Path:
    robot = load_robot("kr5_arc")
    n = 10
    track = HandTrack.empty(n)
    hands = HandTrack(np.arange(n, dtype=np.int64) * 16_666_667, track.position,
                      track.orientation, track.radius, track.flags)
    man = Manifest(name="stall", robot="kr5_arc", joint_names=robot.joint_names,
                   joints_at_seed=tuple(HOME.tolist()), seed_base2world=np.eye(4),
                   hand_rate_hz=60.0, head_rate_hz=60.0)
    head = HeadTrack(hands.t_ns.copy(), np.zeros((n, 3), np.float32),
                     np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1)))
    floor = SpatialMesh(np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], float),
                        np.array([[0, 1, 2], [0, 2, 3]], np.int64))
    save_session(Session(man, floor, hands, head), out)
    save_registration(out, Registration(np.eye(4), "bench", True))
    return out


def trial(path: Path, speed: float, priority: int) -> dict[str, float]:
    robot = load_robot("kr5_arc")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    opts = RealtimeOptions(source=f"udp://127.0.0.1:{port}", duration_s=4.0, priority=priority)
    cfg = GuideConfig(mode="ee")
    out: dict[str, object] = {}
    runner = threading.Thread(target=lambda: out.setdefault("r", run_realtime(path, cfg, opts)))
    runner.start()
    time.sleep(1.2)
    tool = robot.fk(HOME)[:3, 3]
    frames = 60  # one second of drag, then silence
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto((HEADER + "\n").encode(), ("127.0.0.1", port))
        start = time.perf_counter()
        for k in range(frames):
            t = k / 60.0
            p = tool + np.array([0.0, speed * max(t - 0.2, 0.0), 0.0])
            while time.perf_counter() < start + t:
                time.sleep(0.0005)
            line = json.dumps({"t_ns": round(t * 1e9),
                               "right": {"position": [p.tolist()] * 26}})
            tx.sendto(line.encode(), ("127.0.0.1", port))
    runner.join(timeout=30)
    rep = out["r"].report  # type: ignore[attr-defined]
    traj = out["r"].trajectory  # type: ignore[attr-defined]
    stops = rep["watchdog_stops"]
    moving = float(np.abs(traj.velocity).max())
    return {"hand_speed_m_s": speed, "stops": len(stops),
            "rest_after_last_frame_s": stops[0]["from_last_valid_frame_s"] if stops else -1,
            "bound_s": stops[0]["bound_s"] if stops else -1,
            "watchdog_s": cfg.watchdog_s, "max_joint_speed_rad_s": moving,
            "late_cycles": rep["late_cycles"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--priority", type=int, default=10)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = session(Path(tmp) / "s")
        for speed in (0.05, 0.10, 0.15, 0.20, 0.25):
            row = trial(path, speed, args.priority)
            rows.append(row)
            print(json.dumps(row), flush=True)
    print("\n| hand speed (m/s) | at rest after the last frame (ms) | bound: watchdog + braking "
          "(ms) |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['hand_speed_m_s']:.2f} | {1e3 * r['rest_after_last_frame_s']:.0f} | "
              f"{1e3 * r['bound_s']:.0f} |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"trials": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
