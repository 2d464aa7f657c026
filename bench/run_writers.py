"""Benchmark the output writers' choices: per message vs column-wise, side by side.

1. Serializing sensor_msgs/JointState (ROS 2 CDR): the typestore per message vs
   hgcli.io.columnar from numpy columns (same bytes; the script checks).
2. Writing 100,000 serialized messages: mcap, rosbag2 (sqlite3), ROS 1 bag.
3. rerun: ``rr.log`` per transform vs one ``rr.send_columns`` for all of them (to .rrd).

Usage: ``.venv/bin/python bench/run_writers.py [--count 100000]``; medians of 3 runs.
Writes bench/results/run_writers.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hgcli.io import messages
from hgcli.io.mcap_export import write_mcap
from hgcli.io.rosbag_export import write_rosbag1, write_rosbag2

ROOT = Path(__file__).resolve().parent.parent
JOINTS = [f"joint_a{i}" for i in range(1, 7)]


def median_s(fn: Callable[[], object], runs: int = 3) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=100_000)
    args = ap.parse_args()
    n = args.count
    rng = np.random.default_rng(0)
    t = np.arange(n, dtype=np.int64) * 4_000_000
    pos, vel = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    f = messages.MessageFactory(2)
    out: dict[str, object] = {"count": n}

    def per_message() -> list[bytes]:
        return [f.serialize(f.default("sensor_msgs/msg/JointState", header=f.header(int(t[i])),
                                      name=JOINTS, position=pos[i], velocity=vel[i]))
                for i in range(n)]

    def columnar() -> list[bytes]:
        return messages.joint_states(f, JOINTS, t, pos, vel).payloads

    assert per_message()[:1000] == columnar()[:1000]
    per, col = median_s(per_message, 1), median_s(columnar)
    out["serialize"] = {"per_message_s": per, "columnar_s": col, "ratio": per / col}
    print(f"JointState x {n}: per message {per:.2f} s ({n / per:,.0f}/s), column-wise "
          f"{col:.3f} s ({n / col:,.0f}/s): {per / col:.0f}x")

    stream = messages.joint_states(f, JOINTS, t, pos, vel)
    stream1 = messages.joint_states(messages.MessageFactory(1), JOINTS, t, pos, vel)
    writers: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, fn in (
            ("mcap", lambda k: write_mcap([stream], Path(tmp) / f"a{k}.mcap")),
            ("rosbag2_sqlite3", lambda k: write_rosbag2([stream], Path(tmp) / f"b{k}")),
            ("rosbag1", lambda k: write_rosbag1([stream1], Path(tmp) / f"c{k}.bag")),
        ):
            counter = iter(range(10))
            writers[name] = median_s(lambda fn=fn, c=counter: fn(next(c)))
            print(f"write {n} messages, {name}: {writers[name]:.2f} s "
                  f"({1e6 * writers[name] / n:.1f} µs per message)")
    out["write_s"] = writers

    import rerun as rr

    m = min(n, 36_000)
    trans = rng.normal(size=(m, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (m, 1))

    def logged() -> None:
        rec = rr.RecordingStream("bench")
        rec.save(str(rrd))
        for i in range(m):
            rec.set_time("time", duration=i * 0.004)
            rec.log("robot/link", rr.Transform3D(translation=trans[i], quaternion=quat[i]))
        rec.flush()
        rec.disconnect()

    def columns() -> None:
        rec = rr.RecordingStream("bench")
        rec.save(str(rrd))
        rr.send_columns("robot/link", indexes=[rr.TimeColumn("time", duration=t[:m] / 1e9)],
                        columns=rr.Transform3D.columns(translation=trans, quaternion=quat),
                        recording=rec)
        rec.flush()
        rec.disconnect()

    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "bench.rrd"
        lg, cl = median_s(logged, 1), median_s(columns)
    out["rerun"] = {"transforms": m, "log_s": lg, "send_columns_s": cl, "ratio": lg / cl}
    print(f"rerun, {m} transforms: rr.log {lg:.2f} s ({1e6 * lg / m:.0f} µs each), "
          f"send_columns {1e3 * cl:.1f} ms: {lg / cl:.0f}x")
    path = ROOT / "bench" / "results" / "run_writers.json"
    path.write_text(json.dumps(out, indent=2, sort_keys=True) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
