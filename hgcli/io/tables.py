"""Rich tables for people, from the JSON-ready reports of export, replay and run."""

from __future__ import annotations

from pathlib import Path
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
    packages = sorted({str(Path(o["package"]).parent.parent) for o in report["outputs"]
                       if o.get("package")})
    caption = ("meshes as a ROS package: ROS_PACKAGE_PATH (ROS 1) or AMENT_PREFIX_PATH "
               f"(ROS 2) = {', '.join(packages)}") if packages else None
    outs = Table(title=f"export of {report['session']} — safety check at "
                       f"{safety['cycle_s'] * 1e3:g} ms: {state}", title_justify="left",
                 caption=caption, caption_justify="left")
    for col in ("format", "target", "path", "size", "seconds"):
        outs.add_column(col, justify="right" if col in ("size", "seconds") else "left")
    for o in report["outputs"]:
        outs.add_row(o["format"], o["target"], o["path"], _size(o["bytes"]),
                     f"{o['seconds']:.2f}")
    tables = [outs]
    if report["outputs"]:
        topics = Table(title="topics", title_justify="left")
        for col in ("topic", "type", "messages", "latched"):
            topics.add_column(col, justify="right" if col == "messages" else "left",
                              overflow="fold")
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


def profiles_table(profiles: list[dict[str, Any]]) -> Any:
    """The driver profiles ``hgcli export --target`` takes, one row each."""
    from rich.table import Table

    table = Table(title="export targets (--target)", title_justify="left", show_lines=True)
    table.add_column("target", no_wrap=True)
    table.add_column("profile", overflow="fold")
    for p in profiles:
        joints = p["joints"] if isinstance(p["joints"], str) else ", ".join(
            p["joints"].values())
        forward = p["forward_topic"] or "none (the driver has no forward controller)"
        table.add_row(p["name"], "\n".join([
            f"ROS {p['ros_version']} ({p['distro']}): {p['summary']}",
            f"joints: {joints}",
            f"trajectories: {p['trajectory_topic']} ({p['controller']})",
            f"controller cycle (the safety check's): {p['cycle_s'] * 1e3:g} ms",
            f"forward positions: {forward}",
            f"each trajectory ends at rest: {'yes' if p['zero_end_velocity'] else 'no'}"]))
    return table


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


def _stage_cell(stage: dict[str, Any] | None) -> str:
    if stage is None:
        return "[dim]–[/]"
    if stage.get("skipped"):
        return "[dim]skip[/]"
    mark = "[green]ok[/]" if stage["ok"] else "[red]FAIL[/]"
    return f"{mark} {stage['seconds']:.1f}s"


def run_table(report: dict[str, Any]) -> Any:
    """One row per input: each stage (ok, seconds), the gates, the verdict."""
    from rich.table import Table

    title = (f"hgcli run: {report['passed']} passed, {report['failed']} failed in "
             f"{report['seconds']:.1f} s")
    table = Table(title=title, title_justify="left")
    table.add_column("session")
    for stage in ("ingest", "register", "guide", "export", "replay"):
        table.add_column(stage)
    table.add_column("gates")
    table.add_column("result")
    for s in report["sessions"]:
        passed = sum(g["ok"] for g in s["gates"])
        failed = [g["name"] for g in s["gates"] if not g["ok"]]
        gates = (f"[green]{passed}/{len(s['gates'])}[/]" if not failed
                 else "[red]" + ", ".join(failed) + "[/]") if s["gates"] else ""
        table.add_row(s["name"], *(_stage_cell(s["stages"].get(k)) for k in (
            "ingest", "register", "guide", "export", "replay")), gates or "–",
            "[green]pass[/]" if s["ok"] else "[red]FAIL[/]")
    return table


def run_errors(report: dict[str, Any]) -> list[str]:
    """One line per failed stage: which input, which stage, the error."""
    from rich.markup import escape  # errors quote config sections in [brackets]

    lines = []
    for s in report["sessions"]:
        for name, st in s["stages"].items():
            if not st["ok"]:
                lines.append(f"[red]{escape(s['name'])}[/] {name}: {escape(st['error'])}")
        lines += [f"[red]{s['name']}[/] gate {g['name']}: {g['value']} > {g['limit']}"
                  for g in s["gates"] if not g["ok"] and g["value"] is not None]
    return lines


def demo_lines(report: dict[str, Any]) -> list[str]:
    """Where the demo's outputs are and how to open them."""
    lines: list[str] = []
    for s in report["sessions"]:
        replay = s["stages"].get("replay", {})
        if replay.get("ok") and replay["result"].get("path"):
            rrd = replay["result"]["path"]
            lines += ["", f"[bold]rerun replay[/]  {rrd}", f"  open:  rerun {rrd}"]
        export = s["stages"].get("export", {})
        for out in export.get("result", {}).get("outputs", []) if export.get("ok") else []:
            path = out["path"]
            command = next((t for t in out["topics"] if "trajectory" in t), "")
            how = {
                "mcap": [f"  open:  Foxglove (open the file), or: ros2 bag play {path}"],
                "rosbag2": [f"  open:  ros2 bag play {path}",
                            f"  drive: ros2 bag play {path} --topics {command}  (target "
                            f"{out['target']}; 'hgcli export --list-targets' for others)"],
                "rosbag1": [f"  open:  rosbag play {path}",
                            f"  drive: rosbag play {path} --topics {command}  "
                            f"(target {out['target']})"],
            }[out["format"]]
            if out.get("package"):
                how.append(f"  meshes: ROS_PACKAGE_PATH or AMENT_PREFIX_PATH="
                           f"{Path(out['package']).parent.parent}")
            lines += [f"[bold]{out['format']}[/]  {path}", *how]
    if lines:
        lines.append("topics, frames and driver set-up: docs/outputs.md")
    return lines


class StageProgress:
    """A rich progress bar per pipeline stage, counting inputs through it (stderr)."""

    def __init__(self, names: list[str], stages: tuple[str, ...]) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        self.progress = Progress(TextColumn("{task.description:<9}"), BarColumn(),
                                 MofNCompleteColumn(), TextColumn("{task.fields[now]}"),
                                 console=Console(stderr=True), transient=False)
        self.tasks = {s: self.progress.add_task(s, total=len(names), now="") for s in stages}
        self.failed: dict[str, int] = {}

    def __enter__(self) -> StageProgress:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def __call__(self, name: str, stage: str, state: str) -> None:
        if stage == "all":  # a Dask batch reports whole inputs only
            for task in self.tasks.values():
                self.progress.advance(task)
            return
        if stage not in self.tasks:
            return
        task = self.tasks[stage]
        if state == "running":
            self.progress.update(task, now=name)
        else:
            self.progress.advance(task)
            self.progress.update(task, now=f"{name} failed" if state == "failed" else "")
