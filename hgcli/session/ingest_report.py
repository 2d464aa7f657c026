"""Rich tables for people from an ingest summary (``IngestResult.summary``) and the format list."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hgcli.session.formats.base import Importer


def _vec(values: Any, unit: str = "m") -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in values) + f") {unit}"


def summary_tables(summary: Mapping[str, Any]) -> list[Any]:
    """The session summary (sources, tracks, hands, mesh, seed, robot) as rich Tables."""
    from rich.table import Table

    sources = Table(title=f"ingested into {summary['session']}", title_justify="left")
    for col in ("file", "format", "holds", "frame", "units"):
        sources.add_column(col)
    for s in summary["sources"]:
        sources.add_row(s["path"], s["format"], ", ".join(s["provides"]), s["frame"],
                        f"{s['units_m']:g} m")

    facts = Table(show_header=False, title="session", title_justify="left")
    facts.add_column("what", style="bold")
    facts.add_column("value")
    hands, head, mesh = summary["hands"], summary["head"], summary["mesh"]
    facts.add_row("duration", f"{summary['duration_s']:.2f} s")
    facts.add_row("hand frames", f"{hands['frames']} at {hands['rate_hz']:.1f} Hz"
                  f" ({hands['duplicates_dropped']} duplicate time stamps dropped)")
    for h in hands["per_hand"]:
        facts.add_row(f"{h['hand']} hand",
                      f"tracked {100 * h['tracked_share']:.1f} %, dropout "
                      f"{100 * h['dropout_share']:.1f} % in {h['dropouts']} gaps, longest "
                      f"{h['longest_dropout_s']:.2f} s")
    facts.add_row("head samples", f"{head['samples']} at {head['rate_hz']:.1f} Hz"
                  f" ({head['duplicates_dropped']} duplicate time stamps dropped)")
    facts.add_row("mesh", f"{mesh['vertices']} vertices, {mesh['faces']} triangles, "
                  f"{mesh['parts']} part(s), {mesh['area_m2']:.2f} m²")
    facts.add_row("mesh bounds", f"{_vec(mesh['bounds_min'])} to {_vec(mesh['bounds_max'])}")
    facts.add_row("mesh size", _vec(mesh["size_m"]))
    seed = summary["seed"]
    facts.add_row("seed", f"{_vec(seed['position'])}, yaw {seed['yaw_deg']:.1f}°")
    robot = summary["robot"]
    facts.add_row("robot", f"{robot['name']}: " + ", ".join(
        f"{n}={v:.3f}" for n, v in zip(robot["joint_names"], robot["joints_at_seed"],
                                       strict=True)))
    tables: list[Any] = [sources, facts]
    if summary["warnings"]:
        warn = Table(show_header=False, title="warnings", title_justify="left",
                     title_style="bold yellow")
        warn.add_column("warning")
        for w in summary["warnings"]:
            warn.add_row(w)
        tables.append(warn)
    return tables


def formats_table(importers: Mapping[str, Importer]) -> Any:
    """The registry of importers as a rich Table."""
    from rich.table import Table

    table = Table(title="input formats (detected from content; --format to force)",
                  title_justify="left")
    for col in ("name", "holds", "usual suffixes", "what"):
        table.add_column(col)
    for imp in importers.values():
        table.add_row(imp.name, ", ".join(sorted(imp.provides)), " ".join(imp.suffixes),
                      imp.description)
    return table


def formats_list(importers: Mapping[str, Importer]) -> list[dict[str, Any]]:
    """The registry of importers as plain data (for --json)."""
    return [{"name": i.name, "provides": sorted(i.provides), "suffixes": list(i.suffixes),
             "description": i.description} for i in importers.values()]
