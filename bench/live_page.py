"""The headset page over loopback: XR frame to command latency, frames lost, and the
server's per-frame cost, in Debian's headless chromium with IWER in place of a headset.

A drag session (the right palm on the tool, moving it up and down for the whole run) is
turned into an IWER capture at 90 Hz; `hgcli live` (the library call) serves the page;
the page replays the capture at its own 90 Hz (the browser's XR frames, unthrottled, come
faster: those between two recorded frames stream nothing; ``--unpaced``: one recorded
frame per XR frame, as fast as the browser goes) and streams each frame to the server;
the page notes, per frame, the time from handing it to its link to the command that used
it arriving back. Reported:

- **frame → command** (page clock, ms): p50, p99, max, over the frames that got one, and
  the stages on one clock (``frame_to_command_stages``), to the hologram posed from it;
- **frames lost**: sent by the page minus decoded by the server; the rate they were
  streamed at, the gaps between their arrivals at the server, and the XR frame rate the
  browser reached (software WebGL, no vsync cap: ``--disable-frame-rate-limit``);
- **server per-frame cost** (µs): decode + map + hand-off of every frame the page sent,
  re-timed after the run on the recorded frames with the server's own decoder.

    .venv/bin/python bench/live_page.py --seconds 10      (short mode for trying)
    .venv/bin/python bench/live_page.py --seconds 600     (the 10-minute run)
    .venv/bin/python bench/live_page.py --seconds 20 --compare 2   (the page's previous
        link, BEFORE, against today's, alternating; --before SWITCHES for other old
        ways, --before-deflate for the server's permessage-deflate in BEFORE)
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
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.live.web.protocol import N_WEBXR, FrameDecoder, encode_frame
from hgcli.live.web.run import LiveResult
from hgcli.live.web.server import StageTrace
from hgcli.session.store import load_session
from tests.guidance.beyond_sessions import HOME, track, write
from tests.live.captures import KR5, WORLD2XR, capture
from tests.live.harness import LiveRun, drive_page

RESULTS = Path(__file__).resolve().parent / "results"
RATE_HZ = 90


#: The bench's drag: the right palm rests on the tool, then moves it up and back down,
#: DRAG_M high every DRAG_PERIOD_S (at most 3 cm/s), for the whole run, so the hand holds
#: the tool throughout and every frame gets a command of its own (a drag one way leaves
#: the robot's reach within a minute, and the hand lets go).
DRAG_M = 0.1
DRAG_PERIOD_S = 10.0
STILL_S = 0.3


def drag_path(seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times (ns, at 90 Hz) and the palm path (N, 3) world: at rest on the tool for
    ``STILL_S``, then up and down along z, smooth (cosine) at both ends."""
    n = int(seconds * RATE_HZ)
    t = np.arange(n, dtype=np.int64) * (10**9 // RATE_HZ)
    s = np.clip(t * 1e-9 - STILL_S, 0.0, None)
    up = DRAG_M * (1.0 - np.cos(2.0 * np.pi * s / DRAG_PERIOD_S)) / 2.0
    return t, KR5.fk(HOME)[:3, 3] + up[:, None] * np.array([0.0, 0.0, 1.0])


def _session(out: Path, seconds: float) -> tuple[Path, np.ndarray, np.ndarray]:
    t, path = drag_path(seconds)
    return write(out, KR5, track(t, path), HOME), t, path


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


def _decoder_before_after(rev: str, n: int = 6000, block: int = 200) -> dict[str, object]:
    """The server's per-frame cost (decode, map, queue), the decoder of git revision
    ``rev`` and today's, alternating blocks of the same frames in one process (no
    browser): CPU and wall µs, p50 / p99 each, and the same frames out of both."""
    import importlib.util
    import subprocess

    from hgcli.live.web import protocol

    source = subprocess.run(["git", "show", f"{rev}:hgcli/live/web/protocol.py"],
                            capture_output=True, text=True, check=True,
                            cwd=Path(__file__).resolve().parent.parent).stdout
    path = Path(tempfile.mkdtemp(prefix="hgcli-bench-decoder-")) / "protocol_before.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("protocol_before", path)
    assert spec is not None and spec.loader is not None
    before = importlib.util.module_from_spec(spec)
    sys.modules["protocol_before"] = before
    spec.loader.exec_module(before)
    protocol.warm()
    rng = np.random.default_rng(0)
    xr = np.zeros((N_WEBXR, 8))
    xr[:, 6] = 1.0
    xr[:, 7] = 0.01
    msgs = []
    for k in range(n):
        joints = xr.copy()
        joints[:, :3] = rng.normal(0, 0.05, (N_WEBXR, 3)) + np.array([0.2, 1.2, -0.3])
        msgs.append(encode_frame(k, k * 1000 / RATE_HZ, [0, 1.6, 0, 0, 0, 0, 1],
                                 {1: joints}))
    decoders = {"before": before.FrameDecoder(max_rate_hz=0.0),
                "after": protocol.FrameDecoder(max_rate_hz=0.0)}
    times: dict[str, dict[str, list[int]]] = {k: {"cpu": [], "wall": []} for k in decoders}
    same = True
    q: queue.Queue[object] = queue.Queue()
    for b in range(n // block):
        order = ("before", "after") if b % 2 == 0 else ("after", "before")
        out = {}
        for name in order:
            dec = decoders[name]
            frames = []
            for m in msgs[b * block:(b + 1) * block]:
                w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
                frame = dec.decode(m, w0)
                q.put(frame)
                times[name]["cpu"].append(time.thread_time_ns() - c0)
                times[name]["wall"].append(time.perf_counter_ns() - w0)
                frames.append(frame)
            out[name] = frames
        same = same and all(
            np.allclose(getattr(x, f), getattr(y, f), atol=1e-6, equal_nan=True)
            for x, y in zip(out["before"], out["after"], strict=True)
            for f in ("position", "orientation", "radius", "flags", "head"))
    res: dict[str, object] = {"revision_before": rev, "frames": n, "same_frames": same,
                              "load_average": list(os.getloadavg())}
    for name, t in times.items():
        res[name] = {f"{k}_{p}_us": round(float(np.percentile(np.array(v) / 1e3,
                                                              int(p[1:]))), 1)
                     for k, v in t.items() for p in ("p50", "p99")}
    return res


STAGES = (
    ("page: XR frame callback -> handed to the link", "raf", "sent_page"),
    ("page -> server received", "sent_page", "received"),
    ("server: decode, map, queue", "received", "queued"),
    ("queue -> frame worker starts", "queued", "worker_began"),
    ("frame worker: solve, check, hand off", "worker_began", "worker_done"),
    ("-> the command loop's cycle takes it", "worker_done", "taken"),
    ("command loop: rest of its cycle", "taken", "told"),
    ("-> event loop sends the command", "told", "sent_server"),
    ("event loop: JSON out, socket write", "sent_server", "written"),
    ("socket write -> the page's link took it in", "written", "recv_page"),
)
#: after the command is in: until the hologram is posed from it (the next XR frame, from the
#: worker's shared memory; at once on the main thread's link); over the commands posed
POSED = ("the page's link took it in -> hologram posed", "recv_page", "posed")
#: the page hands a frame to its link, the link's ws.send returns (on the page's thread,
#: or in the worker after a hop with ?workerup)
LINK_SENT = ("page: handed to the link -> its ws.send returned", "sent_page", "link_sent")


class StageProbe:
    """Stamps, on the server's clock, when the frame worker starts and ends each frame
    and when a cycle of the command loop takes a new target: wrappers around the two
    methods (a few hundred ns each), installed for the run."""

    def __init__(self) -> None:
        self.worker: list[tuple[int, int, int]] = []
        self.taken: list[tuple[int, int]] = []

    def install(self) -> None:
        from hgcli.guidance import realtime_loop as rl

        process, take = rl.FrameWorker.process, rl.CommandLoop._take_frames
        worker, taken = self.worker, self.taken

        def timed_process(self: rl.FrameWorker, frame: object) -> None:
            began = time.perf_counter_ns()
            process(self, frame)  # type: ignore[arg-type]
            worker.append((frame.line, began, time.perf_counter_ns()))  # type: ignore[attr-defined]

        def timed_take(self: rl.CommandLoop) -> None:
            seen = self.state.seen_seq
            take(self)
            if self.state.seen_seq != seen:
                taken.append((self.records.frame_lines[self.state.seen_seq][0],
                              time.perf_counter_ns()))

        rl.FrameWorker.process = timed_process  # type: ignore[method-assign]
        rl.CommandLoop._take_frames = timed_take  # type: ignore[method-assign]


def _percentiles(ms: np.ndarray) -> dict[str, float]:
    # the means too: over the same frames, the stages' means add up to the total's (their
    # medians need not)
    return {"p50_ms": round(float(np.percentile(ms, 50)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "mean_ms": round(float(ms.mean()), 3)}


def _stages(page_stages: list[dict[str, Any]], trace: StageTrace,
            probe: StageProbe) -> dict[str, object]:
    """Per frame that got its own command: the time in each stage, on the server's clock
    (the page's clock mapped onto it between the bounds the two directions' fastest
    messages give), medians and p99 per stage."""
    stamp: dict[int, dict[str, float]] = {}
    after_frame = []
    for rec in page_stages:
        if rec["frame"] is None:
            continue
        s = {"raf": rec["frame"], "sent_page": rec["sent"], "recv_page": rec["received"]}
        for key, name in (("link_sent", "linkSent"), ("posed", "posed")):
            if rec.get(name) is not None:
                s[key] = rec[name]
        stamp[int(rec["seq"])] = {k: float(v) * 1e6 for k, v in s.items()}
        if rec.get("frameEnd"):
            after_frame.append(float(rec["received"]) - float(rec["frameEnd"]))
    for seq, received, queued in trace.received:
        if seq in stamp:
            stamp[seq] |= {"received": received, "queued": queued}
    for line, began, done in probe.worker:
        if line in stamp:
            stamp[line] |= {"worker_began": began, "worker_done": done}
    for line, at in probe.taken:
        if line in stamp:
            stamp[line].setdefault("taken", at)
    for key, log in (("told", trace.told), ("sent_server", trace.sent),
                     ("written", trace.written)):
        for line, at in log:
            if line in stamp:
                stamp[line].setdefault(key, at)
    keys = {k for _, a, b in STAGES for k in (a, b)}
    full = [s for s in stamp.values() if keys <= s.keys()]
    if not full:
        return {"frames": 0}
    # The page's clock onto the server's (both steady, but their origins differ): a frame
    # reaches the server after its XR frame callback began and a command reaches the page
    # after its socket write, so the offset lies between the two directions' fastest
    # times; their 1st percentiles (one mismatched stamp must not set it) bound it, the
    # midpoint is taken. That splits the browser + loopback time between the two
    # directions only to within ``split_within_ms``; their sum is exact (page clock).
    up = float(np.percentile([s["received"] - s["raf"] for s in full], 1))
    down = float(np.percentile([s["recv_page"] - s["written"] for s in full], 1))
    offset = (up - down) / 2
    exact = np.array([(s["recv_page"] - s["raf"]) - (s["written"] - s["received"])
                      for s in full]) / 1e6
    for s in full:
        for k in ("raf", "sent_page", "recv_page", "link_sent", "posed"):
            if k in s:
                s[k] += offset
    out: dict[str, object] = {
        "frames": len(full), "split_within_ms": abs(up + down) / 2 / 1e6,
        "browser_and_loopback_both_ways_ms": _percentiles(exact)}
    rows = {}
    for name, a, b in (*STAGES, ("total: XR frame -> the page's link took it in", "raf",
                                 "recv_page")):
        rows[name] = _percentiles(np.array([s[b] - s[a] for s in full]) / 1e6)
    for name, a, b in (LINK_SENT, POSED, ("total: XR frame -> hologram posed", "raf",
                                          "posed")):
        have = [s for s in full if b in s]
        if have:
            rows[name] = _percentiles(np.array([s[b] - s[a] for s in have]) / 1e6)
            rows[name]["count"] = len(have)
    out["stages"] = rows
    if after_frame:
        # how long after the page's last XR frame callback ended a command was taken in
        ms = np.array(after_frame)
        out["page_receive_after_frame_end_ms"] = {
            "p10": float(np.percentile(ms, 10)), "p50": float(np.percentile(ms, 50)),
            "p90": float(np.percentile(ms, 90))}
    return out


def _print_stages(st: dict[str, object]) -> None:
    print(f"page took a command in, after its last XR frame ended: "
          f"{st.get('page_receive_after_frame_end_ms')}; browser + loopback both ways "
          f"{st.get('browser_and_loopback_both_ways_ms')}; the split within "
          f"{st.get('split_within_ms')} ms", file=sys.stderr)
    rows = st.get("stages")
    if not isinstance(rows, dict):
        return
    for name, v in rows.items():
        print(f"{name:50s} p50 {v['p50_ms']:7.3f} ms  p99 {v['p99_ms']:7.3f} ms  "
              f"mean {v['mean_ms']:7.3f} ms", file=sys.stderr)


#: the page's previous way, for ``--compare`` (the same run, alternating before / after):
#: the frames sent through the worker's socket too (``--before``: other switches, e.g.
#: ``mainlink&drawroom``, one socket on the page's main thread and the emulated room drawn
#: every XR frame)
BEFORE = "workerup"


def one_run(args: argparse.Namespace, tmp: Path, query: str,
            probe: StageProbe, deflate: bool = False) -> dict[str, object]:
    """One served page, one browser, ``args.seconds`` of capture; what it measured."""
    tmp.mkdir(parents=True)
    probe.worker.clear()
    probe.taken.clear()
    start, t, right = _session(tmp / "start", args.seconds)
    cap = capture(t, right)
    run = LiveRun(tmp / "out", start)
    assert run.server is not None
    trace = run.server.trace = StageTrace()
    run.server.deflate = deflate
    began = time.perf_counter()
    page = drive_page(run.url, cap, tmp, timeout_s=args.seconds * 20 + 300,
                      viewport={"width": 480, "height": 320},
                      extraFlags=["--disable-frame-rate-limit", "--disable-gpu-vsync"],
                      timeoutMs=int(args.seconds * 20_000 + 120_000), nodraw=not args.draw,
                      query=query, paced=not args.unpaced,
                      displayHz=0 if args.unpaced else args.display_hz)
    wall = time.perf_counter() - began
    result = run.finish()
    arrived = np.array([r[1] for r in trace.received], float) / 1e6
    gaps = np.diff(arrived)
    st = page["status"]
    lat = np.array(st["latenciesMs"], float)
    span_ms = st["streamedMs"][1] - st["streamedMs"][0]
    stream = result.report["stream"]
    return {
        "capture_frames": len(cap["frames"]), "capture_rate_hz": RATE_HZ,
        "page_query": query, "page_link": st.get("link"), "deflate": deflate,
        "cross_origin_isolated": st.get("isolated"),
        "frames_sent": st["framesSent"], "frames_received": stream["frames"],
        "frames_lost": st["framesSent"] - stream["frames"], "dropped": stream["dropped"],
        "stream": {k: v for k, v in stream.items() if k != "warnings"},
        "stream_rate_hz": (st["framesSent"] - 1) / (span_ms / 1e3),
        "xr_frame_rate_hz": st["xrFrames"] / (span_ms / 1e3),
        "paced": not args.unpaced, "display_hz": 0 if args.unpaced else args.display_hz,
        "server_arrivals": {
            "rate_hz": (len(arrived) - 1) / ((arrived[-1] - arrived[0]) / 1e3),
            "gap_p50_ms": float(np.percentile(gaps, 50)),
            "gap_p99_ms": float(np.percentile(gaps, 99)), "gap_max_ms": float(gaps.max()),
            "gaps_over_2_frames": int(np.count_nonzero(gaps > 2e3 / RATE_HZ))},
        "frame_to_command_ms": {
            "count": len(lat), "share_of_frames_sent": len(lat) / max(st["framesSent"], 1),
            "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)), "max": float(lat.max())},
        "frame_to_command_stages": _stages(st["stages"], trace, probe),
        "server_frame_cost": _server_cost(result),
        "guidance_frame_latency_us": result.report["frame_latency"],
        "late_cycles": result.report["late_cycles"], "wall_s": wall,
        "page_draws": args.draw, "load_average": list(os.getloadavg()),
    }


TARGETS = {"frame_to_command_p50_ms": 5, "frame_to_command_p99_ms": 15,
           "server_p99_us": 100, "lost": 0, "rate_hz": 90}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--name", default="live_page")
    ap.add_argument("--draw", action="store_true",
                    help="let the page draw each XR frame (software WebGL here)")
    ap.add_argument("--unpaced", action="store_true",
                    help="stream one recorded frame per XR frame, as fast as the browser "
                         "runs (default: at the capture's 90 Hz, XR frames between "
                         "skipped)")
    ap.add_argument("--display-hz", type=float, default=RATE_HZ,
                    help="XR frames held to this rate, as a headset's display would "
                         "(0: as fast as the browser goes)")
    ap.add_argument("--query", default="",
                    help="more of the page's URL switches (mainlink, drawroom)")
    ap.add_argument("--compare", type=int, default=0, metavar="PAIRS",
                    help="PAIRS runs of the page's previous ways (BEFORE) and of today's, "
                         "alternating, side by side")
    ap.add_argument("--before", default=BEFORE,
                    help=f"the page's URL switches for --compare's BEFORE (default {BEFORE})")
    ap.add_argument("--before-deflate", action="store_true",
                    help="--compare's BEFORE with permessage-deflate on, as the server had")
    ap.add_argument("--cost-before", metavar="REV",
                    help="only the server's per-frame cost: the decoder of git revision "
                         "REV against today's, alternating, in one process")
    args = ap.parse_args()
    if args.cost_before:
        res = _decoder_before_after(args.cost_before)
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / f"{args.name}.json").write_text(json.dumps(res, indent=1) + "\n")
        print(json.dumps(res, indent=1))
        return
    tmp = Path(tempfile.mkdtemp(prefix="hgcli-bench-live-"))
    probe = StageProbe()
    probe.install()
    out: dict[str, object]
    if args.compare:
        runs: dict[str, list[dict[str, object]]] = {"before": [], "after": []}
        for k in range(2 * args.compare):
            which = "before" if k % 2 == 0 else "after"
            before = which == "before"
            one = one_run(args, tmp / str(k), args.before if before else "", probe,
                          deflate=before and args.before_deflate)
            print(f"--- {which}: frame -> command {one['frame_to_command_ms']}, "
                  f"load {one['load_average']}", file=sys.stderr)
            _print_stages(one["frame_to_command_stages"])  # type: ignore[arg-type]
            runs[which].append(one)
        out = {"compare": runs, "before_query": args.before,
               "before_deflate": args.before_deflate, "targets": TARGETS}
    else:
        out = one_run(args, tmp / "run", args.query, probe) | {"targets": TARGETS}
        _print_stages(out["frame_to_command_stages"])  # type: ignore[arg-type]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
