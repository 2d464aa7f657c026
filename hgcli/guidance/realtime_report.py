"""The real-time run's report: latency percentiles, late cycles, stops, and lines for people.

:func:`build_report` turns what the loop recorded into the report's dict (its keys are
documented in docs/realtime.md and are a stable contract); :func:`report_lines` renders
it in a few lines for the terminal; :func:`check_stream` fails a run whose stream lost most
of its frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.errors import GuidanceError
from hgcli.guidance.realtime_loop import LoopState, Records

MOST_DROPPED = 0.5   # a stream that lost more than this share of its frames failed


def percentiles(values_ns: NDArray[Any]) -> dict[str, float]:
    """Count, median, p99, p99.9, max and mean of ``values_ns`` (ns), in µs."""
    if len(values_ns) == 0:
        return {"count": 0}
    us = np.asarray(values_ns, np.float64) / 1e3
    p = np.percentile(us, [50, 99, 99.9])
    return {"count": len(us), "median_us": float(p[0]), "p99_us": float(p[1]),
            "p999_us": float(p[2]), "max_us": float(us.max()), "mean_us": float(us.mean())}


def latency_report(records: Records, state: LoopState, wall0_ns: int,
                   cycle_ns: int) -> dict[str, Any]:
    """The frame and cycle timing part of the report (``wall0_ns``: the clock's origin)."""
    fr = records.frames.view()
    lat = records.latency.view()
    cycles = records.cycles.view()
    commands = records.commands.n
    return {
        "frames": len(fr),
        "commands": commands,
        "rate_hz": 1e9 / cycle_ns,
        "frame_latency": percentiles(lat[:, 0]),
        "frame_wait": percentiles(lat[:, 1]),
        "frame_compute": percentiles(lat[:, 0] - lat[:, 1]),
        "frame_collision_check": percentiles(lat[:, 2]),
        "slowest_frames_s": sorted(((fr[lat[:, 0].argsort()[-5:], 1] - wall0_ns)
                                    * 1e-9).round(3).tolist()) if len(lat) else [],
        "frame_to_command_latency": percentiles(np.asarray(records.to_command, np.int64)),
        "cycle_compute": percentiles(cycles[:, 0]),
        "slowest_cycles_s": sorted((cycles[:, 0].argsort()[-5:] * cycle_ns * 1e-9).round(3)
                                   .tolist()) if len(cycles) else [],
        "late_cycles": state.late,
        "late_share": state.late / max(commands, 1),
        "watchdog_stops": state.stops,
    }


def report_lines(report: dict[str, Any], path: Path) -> list[str]:
    """A few lines for people: what ran, latency, late cycles, stops, what was written."""
    from rich.markup import escape  # warnings quote config keys in [brackets]

    lat = report["frame_latency"]
    cmd = report["frame_to_command_latency"]
    lines = [f"[bold]real time[/] {report['source']} (pace {report['pace']:g}x), "
             f"{report['wall_s']:.1f} s: {report['frames']} frames, {report['commands']} "
             f"commands at {report['rate_hz']:g} Hz"]
    if lat.get("count"):
        lines.append(f"frame latency (arrival to target): median {lat['median_us']:.0f} us, "
                     f"p99 {lat['p99_us']:.0f} us, p99.9 {lat['p999_us']:.0f} us, max "
                     f"{lat['max_us']:.0f} us")
    if cmd.get("count"):
        lines.append(f"arrival to first command: median {cmd['median_us']:.0f} us, p99 "
                     f"{cmd['p99_us']:.0f} us")
    lines.append(f"late cycles: {report['late_cycles']} of {report['commands']} "
                 f"({100 * report['late_share']:.3f} %)")
    for stop in report["watchdog_stops"]:
        kind = "watchdog" if stop["reason"] == "timeout" else stop["reason"]
        lines.append(f"{kind} stop: at rest {stop['from_last_valid_frame_s'] * 1e3:.0f} ms "
                     f"after the last valid frame (bound {stop['bound_s'] * 1e3:.0f} ms)")
    if "stream" in report:
        st = report["stream"]
        lines.append(f"stream: {st['frames']} frames of {st['lines']} lines; malformed "
                     f"{st['malformed']}, out of order {st['out_of_order']}, duplicate "
                     f"{st['duplicate']}, rate limited {st['rate_limited']}")
        lines += [f"[yellow]warning:[/] {escape(w)}" for w in st["warnings"][:5]]
    lines += [f"[yellow]warning:[/] {escape(w)}" for w in report.get("warnings", [])]
    if "collision" in report:
        c = report["collision"]
        lines.append(f"collision: closest {c['min_clearance_m'] * 1e3:.0f} mm "
                     f"({' / '.join(c['closest'])}), margin {c['margin_m'] * 1e3:.0f} mm, "
                     f"{c['slowdowns']} slow-downs, {c['stops']} stops")
    safety = report["safety"]
    bad = sum(v for k, v in safety.items() if k.endswith("violations"))
    lines.append(f"limits: {'ok' if bad == 0 else f'{bad} violations'}")
    if report.get("mcap"):
        lines.append(f"MCAP: {report['mcap']} ({report['mcap_messages']} messages)")
    held = report.get("rsi", {}).get("held_up", {})
    if held.get("times"):
        lines.append(f"robot: the guidance was held up {held['times']} times; the robot "
                     f"followed the plan ahead for {held['cycles']} cycles")
    if report.get("rsi", {}).get("record"):
        lines.append(f"robot record: {report['rsi']['record']}")
    lines.append(f"trajectory: {path}")
    return lines


def check_stream(report: dict[str, Any]) -> None:
    """Raise GuidanceError when the stream's input was mostly dropped (the trajectory is
    written, but a run that guided by a fraction of the hand must not pass quietly)."""
    st = report.get("stream")
    if st is None or st.get("dropped_share", 0.0) <= MOST_DROPPED:
        return
    why = max(("rate_limited", "malformed", "out_of_order", "duplicate", "time_jumps",
               "queue_dropped"), key=lambda k: st.get(k, 0))
    raise GuidanceError(
        f"the stream dropped {st['dropped']} of {st['dropped'] + st['frames']} frames "
        f"({100 * st['dropped_share']:.0f} %, mostly {why.replace('_', ' ')}): the robot "
        "was guided by a fraction of the hand",
        hint="give a recorded stream as a file (--stream FILE, or stdin redirected from "
             "it: both are paced by their time stamps); a pipe faster than the flood "
             "limit is cut (docs/realtime.md)" if why == "rate_limited" else
             "check the sender's line format (docs/realtime.md)")
