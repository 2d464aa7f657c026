"""The rich table ``hgcli guide`` prints for people (``--json`` prints the summary)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hgcli.session.artifacts import Trajectory


def summary_table(traj: Trajectory, path: Path) -> Any:
    """One table: what was computed, what happened, how safe and how faithful."""
    from rich.table import Table

    s = traj.summary
    table = Table(title=f"guide → {path}", show_header=False)
    table.add_column("what", style="bold")
    table.add_column("value")
    table.add_row("frames", f"{s['frames']} over {s['duration_s']:.1f} s, "
                            f"engaged {100 * s['engaged_share']:.0f} %")
    table.add_row("commands", f"{s['commands']} at {s['rate_hz']:.2f} Hz")
    events = ", ".join(f"{k} {v}" for k, v in s["events"].items()) or "none"
    table.add_row("events", events)
    safety = s["safety"]
    table.add_row("limits", "no violation" if not any(
        v for k, v in safety.items() if k.endswith("violations")) else str(safety))
    limit = traj.config["cartesian_speed_limit_m_s"] * 1e3
    table.add_row("fastest link point", f"{safety['max_link_speed_m_s'] * 1e3:.0f} mm/s "
                                        f"(limit {limit:.0f})")
    if traj.config.get("unsafe_speed"):
        table.add_row("[bold red]UNSAFE SPEED[/]", f"--unsafe-speed: limit {limit:.0f} mm/s; "
                      "export refuses this trajectory without --force")
    fid = s.get("fidelity")
    if fid and "median_m" in fid:
        table.add_row("fidelity", f"median {fid['median_m'] * 1e3:.1f} mm, p95 "
                                  f"{fid['p95_m'] * 1e3:.1f} mm at lag {fid['lag_s'] * 1e3:.0f} "
                                  f"ms; {100 * fid['motion_realised']:.0f} % of hand motion")
    if fid and "tracked" in fid:
        tr, fl = fid["tracked"], fid["drift_floor"]
        table.add_row("vs tracked hand", f"median {tr['median_m'] * 1e3:.1f} mm, p95 "
                                         f"{tr['p95_m'] * 1e3:.1f} mm (headset drift "
                                         f"alone: median {fl['median_m'] * 1e3:.1f} mm, "
                                         f"p95 {fl['p95_m'] * 1e3:.1f} mm)")
    if fid and "contacts" in fid:
        c = fid["contacts"]
        table.add_row("contacts", f"{c['matched']} of {c['scripted']} scripted matched, "
                                  f"{c['spurious_engages']} other engages")
    from rich.markup import escape

    for w in s.get("warnings", []):
        table.add_row("warning", escape(w))     # warnings quote config keys in [brackets]
    table.add_row("time", f"{sum(s['timing_s'].values()):.2f} s")
    return table
