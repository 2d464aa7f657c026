"""The headset page over loopback: XR frame to command latency, frames lost, and the
server's per-frame cost, in Debian's headless chromium with IWER in place of a headset.

A drag session (the right palm on the tool, pushing it) is turned into an IWER capture
at 90 Hz; `hgcli live` (the library call) serves the page; the page replays the capture
one recorded frame per XR frame and streams each frame to the server; the page notes,
per frame, the time from sending it to the command that used it arriving back.
Reported:

- **frame → command** (page clock, ms): p50, p99, max, over the frames that got one;
- **frames lost**: sent by the page minus decoded by the server, and the XR frame rate
  the browser reached (software WebGL, no vsync cap: ``--disable-frame-rate-limit``);
- **server per-frame cost** (µs): decode + map + hand-off of every frame the page sent,
  re-timed after the run on the recorded frames with the server's own decoder.

    .venv/bin/python bench/live_page.py --seconds 10      (short mode for trying)
    .venv/bin/python bench/live_page.py --seconds 600     (the 10-minute run)
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.live.web.protocol import N_WEBXR, FrameDecoder, encode_frame
from hgcli.live.web.run import LiveResult
from hgcli.session.store import load_session
from tests.guidance.beyond_sessions import HOME, tool_push, track, write
from tests.live.captures import KR5, WORLD2XR, capture
from tests.live.harness import LiveRun, drive_page

RESULTS = Path(__file__).resolve().parent / "results"
RATE_HZ = 90


def _session(out: Path, seconds: float) -> tuple[Path, np.ndarray, np.ndarray]:
    t, right = tool_push(KR5, seconds, [0.0, 0.03, 0.0], still_s=0.3)
    # tool_push samples at the tests' rate; resample the same path at 90 Hz.
    n = int(seconds * RATE_HZ)
    t90 = np.arange(n, dtype=np.int64) * (10**9 // RATE_HZ)
    path = np.stack([np.interp(t90, t - t[0], right[:, k]) for k in range(3)], axis=1)
    return write(out, KR5, track(t90, path), HOME), t90, path


def _server_cost(result: LiveResult) -> dict[str, float]:
    hands = load_session(result.session).hands
    rng = np.random.default_rng(0)
    decoder = FrameDecoder(max_rate_hz=0.0)
    q: queue.Queue[object] = queue.Queue()
    xr = np.zeros((N_WEBXR, 8))
    xr[:, 6] = 1.0
    msgs = []
    for k in range(len(hands)):
        joints = xr.copy()
        joints[:, :3] = hands.position[k, 1, 1:] @ WORLD2XR.T + rng.normal(0, 1e-4, (25, 3))
        msgs.append(encode_frame(k, float(hands.t_ns[k]) * 1e-6, [0, 1.6, 0, 0, 0, 0, 1],
                                 {1: joints}))
    wall, cpu = [], []
    for m in msgs:
        began, began_cpu = time.perf_counter_ns(), time.thread_time_ns()
        frame = decoder.decode(m, began)
        q.put(frame)
        wall.append(time.perf_counter_ns() - began)
        cpu.append(time.thread_time_ns() - began_cpu)
    out: dict[str, float] = {"frames": len(msgs) - 10}
    # Wall time includes the waits of a loaded machine (other processes run); the
    # thread's CPU time is what the server itself spends.
    for name, values in (("wall", wall), ("cpu", cpu)):
        us = np.array(values[10:], float) / 1e3
        out |= {f"{name}_p50_us": float(np.percentile(us, 50)),
                f"{name}_p99_us": float(np.percentile(us, 99)),
                f"{name}_max_us": float(us.max())}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--name", default="live_page")
    ap.add_argument("--draw", action="store_true",
                    help="let the page draw each XR frame (software WebGL here)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="hgcli-bench-live-"))
    start, t, right = _session(tmp / "start", args.seconds)
    cap = capture(t, right)
    run = LiveRun(tmp / "out", start)
    began = time.perf_counter()
    page = drive_page(run.url, cap, tmp, timeout_s=args.seconds * 20 + 300,
                      viewport={"width": 480, "height": 320},
                      extraFlags=["--disable-frame-rate-limit", "--disable-gpu-vsync"],
                      timeoutMs=int(args.seconds * 20_000 + 120_000), nodraw=not args.draw)
    wall = time.perf_counter() - began
    result = run.finish()
    st = page["status"]
    lat = np.array(st["latenciesMs"], float)
    stream = result.report["stream"]
    out = {
        "capture_frames": len(cap["frames"]), "capture_rate_hz": RATE_HZ,
        "frames_sent": st["framesSent"], "frames_received": stream["frames"],
        "frames_lost": st["framesSent"] - stream["frames"], "dropped": stream["dropped"],
        "stream": {k: v for k, v in stream.items() if k != "warnings"},
        "xr_frame_rate_hz": st["framesSent"] / (page["replayMs"] / 1e3),
        "frame_to_command_ms": {
            "count": len(lat), "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)), "max": float(lat.max())},
        "server_frame_cost": _server_cost(result),
        "guidance_frame_latency_us": result.report["frame_latency"],
        "late_cycles": result.report["late_cycles"], "wall_s": wall,
        "page_draws": args.draw, "load_average": list(os.getloadavg()),
        "targets": {"frame_to_command_p50_ms": 5, "frame_to_command_p99_ms": 15,
                    "server_p99_us": 100, "lost": 0, "rate_hz": 90},
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
