"""Rich tables for people, from the JSON-ready reports of export, replay and run."""

from __future__ import annotations

from typing import Any


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def export_tables(report: dict[str, Any]) -> list[Any]:
    """The outputs (format, path, size, time) and the topics of the first output."""
    from rich.table import Table

    safety = report["safety"]
    state = "ok" if safety["ok"] else ("FORCED past violations" if report["forced"]
                                       else "violations")
    outs = Table(title=f"export of {report['session']} — safety check at "
                       f"{safety['cycle_s'] * 1e3:g} ms: {state}", title_justify="left")
    for col in ("format", "target", "path", "size", "seconds"):
        outs.add_column(col, justify="right" if col in ("size", "seconds") else "left")
    for o in report["outputs"]:
        outs.add_row(o["format"], o["target"], o["path"], _size(o["bytes"]),
                     f"{o['seconds']:.2f}")
    tables = [outs]
    if report["outputs"]:
        topics = Table(title="topics", title_justify="left")
        for col in ("topic", "type", "messages", "latched"):
            topics.add_column(col, justify="right" if col == "messages" else "left")
        for name, info in sorted(report["outputs"][0]["topics"].items()):
            topics.add_row(name, info["type"], str(info["count"]),
                           "yes" if info["latched"] else "")
        tables.append(topics)
    if safety["violations"]:
        bad = Table(title="limit violations", title_justify="left")
        for col in ("kind", "joint", "value", "limit", "t (s)", "cycles"):
            bad.add_column(col)
        for v in safety["violations"]:
            bad.add_row(v["kind"], v["joint"], f"{v['value']:.4g}", f"{v['limit']:.4g}",
                        f"{v['t_ns'] / 1e9:.3f}", str(v["count"]))
        tables.append(bad)
    return tables


def replay_lines(result: dict[str, Any]) -> list[str]:
    """What a replay wrote or streamed, and how to open it."""
    lines = []
    if result["path"]:
        lines.append(f"wrote {result['path']} ({_size(result['bytes'])}, "
                     f"{result['seconds']['total']:.1f} s); open it with: rerun "
                     f"{result['path']}")
    if result["connect"]:
        lines.append(f"streamed to {result['connect']}")
    if result["spawned"]:
        lines.append("streamed to a local viewer")
    temporal = {k: v for k, v in result["rows"].items() if v}
    lines.append(f"{len(result['rows'])} entities, {sum(temporal.values())} rows on the "
                 "time line")
    lines += [f"[yellow]warning:[/] {w}" for w in result["warnings"]]
    return lines
