"""The hgcli command line: one thin function per command over the library.

This is the only module that imports typer. Library errors (HgcliError) become one line on
stderr and exit code 1; usage errors exit 2; tracebacks only with --debug. Heavy libraries
are imported inside the commands, so ``hgcli --help`` stays fast.
"""

# No "from __future__ import annotations": typer would then evaluate every annotation
# string at each start, about 0.1 s of every command.
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, NoReturn, TypeVar

import typer

from hgcli import __version__
from hgcli.errors import HgcliError

app = typer.Typer(
    name="hgcli",
    help="Sensorless hand guidance for industrial robots from AR-headset recordings.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)
robot_app = typer.Typer(help="Inspect a robot description: joints, limits, meshes, kinematics.",
                        no_args_is_help=True)
app.add_typer(robot_app, name="robot")

_state = {"debug": False}
R = TypeVar("R")

# ---- shared options -----------------------------------------------------------------------
RobotArg = Annotated[str, typer.Argument(metavar="ROBOT",
                                         help="Built-in robot name (kr5_arc) or a URDF path.",
                                         show_default=False)]
PackagePathOpt = Annotated[
    list[Path] | None,
    typer.Option("--package-path", "-p", metavar="DIR",
                 help="Folder to search for package:// meshes (repeatable; ROS_PACKAGE_PATH "
                      "is searched after these)."),
]
TipOpt = Annotated[str | None, typer.Option("--tip", help="Tip link of the chain "
                                                           "(default: tool0, else the end "
                                                           "of the longest chain).")]
SessionArg = Annotated[Path, typer.Argument(metavar="SESSION", help="Session folder.",
                                            show_default=False)]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON report for scripts.")]
ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", metavar="FILE",
                                                 help="TOML config file with stage sections.")]
WaitOpt = Annotated[bool, typer.Option("--wait", help="When another hgcli writes the session, "
                                       "wait for it instead of failing.")]


def fail(err: BaseException) -> NoReturn:
    """Print one line for the user and exit; the traceback only with --debug."""
    if _state["debug"]:
        raise err
    from rich.markup import escape

    from hgcli.console import stderr_console

    console = stderr_console()
    # Messages name config sections like [guide]: escape them so rich prints them as text.
    if isinstance(err, HgcliError):
        console.print(f"[bold red]error:[/] {escape(str(err))}", highlight=False,
                      soft_wrap=True)
        raise typer.Exit(code=err.exit_code) from None
    console.print(f"[bold red]internal error:[/] {type(err).__name__}: {escape(str(err))} "
                  "(run with --debug for the traceback, and please report it)",
                  highlight=False, soft_wrap=True)
    raise typer.Exit(code=1) from None


def guarded(fn: Callable[[], R], *, lock: Path | None = None, wait: bool = False,
            new: bool = False, reads: Path | None = None) -> R:
    """Run a command body, turning errors into one clear line.

    ``lock``: the session the command writes, held locked for the body (``new``: it may not
    exist yet); ``reads``: a session it only reads. A missing session is the error, the
    same line for every command, before anything else is read.
    """
    try:
        from hgcli.session.store import require_session

        if reads is not None:
            require_session(reads)
        if lock is None:
            return fn()
        from hgcli.session.lock import session_lock

        if not new:
            require_session(lock)
        with session_lock(lock, wait=wait):
            return fn()
    except (typer.Exit, typer.Abort, KeyboardInterrupt):
        raise
    except Exception as err:  # the CLI edge: every error becomes one line
        fail(err)


def parse_floats(text: str, what: str) -> list[float]:
    """Comma-separated numbers, or a usage error naming the option."""
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"{what} takes comma-separated numbers, got {text!r}") from None


def _compile(groups: Any, force: bool = False) -> Any:
    """Compile the cold guidance kernels of ``groups`` (all of them with ``force``): one
    line on stderr, then a progress bar (on a terminal). Returns the warm-up report."""
    from hgcli.guidance.warmup import cold_groups, estimate_s, warm

    cold = list(groups) if force else cold_groups(groups)
    if not cold:
        return warm(())
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from hgcli.console import stderr_console

    err = stderr_console()
    err.print(f"compiling guidance kernels ({', '.join(cold)}), once per install: "
              f"~{estimate_s(cold):.0f} s", highlight=False, soft_wrap=True)
    with Progress("{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=err, transient=True) as bar:
        task = bar.add_task("compiling", total=None)
        return warm(cold, force=True, progress=lambda step, done, total: bar.update(
            task, description=step, completed=done, total=total))


def _compile_first(mode: str, collision: bool, realtime: bool) -> None:
    """Before a guide run: compile what it needs when that is not cached yet."""
    from hgcli.guidance.warmup import groups_for

    _compile(groups_for(mode, collision, realtime))


def _version(value: bool) -> None:
    if value:
        typer.echo(f"hgcli {__version__}")
        raise typer.Exit()


@app.callback()
def main_callback(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Sensorless hand guidance for industrial robots from AR-headset recordings."""
    _state["debug"] = debug


# ---- robot ----------------------------------------------------------------------------------
def _load(robot: str, package_path: list[Path] | None, tip: str | None) -> Any:
    from hgcli.robot import load_robot

    return load_robot(robot, package_paths=package_path or (), tip_link=tip)


@robot_app.command("show")
def robot_show(robot: RobotArg, package_path: PackagePathOpt = None, tip: TipOpt = None,
               json_out: JsonOpt = False) -> None:
    """Show a robot's joints, limits, speeds, links and mesh sizes."""

    def body() -> None:
        from hgcli.console import print_json, stdout_console
        from hgcli.robot.report import describe, show_table

        info = describe(_load(robot, package_path, tip))
        if json_out:
            print_json(info)
            return
        console = stdout_console()
        for table in show_table(info):
            console.print(table)

    guarded(body)


@robot_app.command("fk")
def robot_fk(
    robot: RobotArg,
    joints: Annotated[str, typer.Option("--joints", "-j", metavar="Q1,Q2,…",
                                        help="Joint values, comma-separated "
                                        "(rad, or degrees with --deg; m for prismatic).")],
    deg: Annotated[bool, typer.Option("--deg", help="Joint values are in degrees.")] = False,
    package_path: PackagePathOpt = None,
    tip: TipOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Forward kinematics: the pose of every link and of the tip, in the base frame."""
    values = parse_floats(joints, "--joints")

    def body() -> None:
        import numpy as np

        from hgcli.console import print_json, stderr_console, stdout_console
        from hgcli.robot.report import fk_table, forward_kinematics, limits_warning

        model = _load(robot, package_path, tip)
        q = np.asarray(values, float)
        if deg:
            q = np.where(model.is_prismatic, q, np.radians(q)) if len(q) == model.dof else q
        info = forward_kinematics(model, q)
        warning = limits_warning(info, deg)
        if warning:
            from rich.markup import escape

            stderr_console().print(f"[bold yellow]warning:[/] {escape(warning)}",
                                   highlight=False, soft_wrap=True)
        if json_out:
            print_json(info)
        else:
            stdout_console().print(fk_table(info))

    guarded(body)


# ---- pipeline stages ----------------------------------------------------------------------
def _per_file(option: str, values: list[str] | None, files: list[Path]) -> tuple[
        str | None, dict[Path, str]]:
    """``--option VALUE`` (every file) and ``--option FILE=VALUE`` (one file, repeatable)."""
    everywhere: str | None = None
    per_file: dict[Path, str] = {}
    for value in values or []:
        target, sep, name = value.rpartition("=")
        if not sep:
            everywhere = value
            continue
        matches = [f for f in files if str(f) == target or f.name == target]
        if not matches:
            raise typer.BadParameter(f"{option} {value}: {target!r} is not one of the FILES")
        for f in matches:
            per_file[f] = name
    return everywhere, per_file


@app.command()
def ingest(
    files: Annotated[list[Path] | None, typer.Argument(
        metavar="FILES...", help="Recordings: spatial mesh (Device Portal OBJ, OBJ, PLY, GLB, "
        "STL), hands and head (hl2ss .bin, IWER capture, hgcli CSV).", show_default=False)
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Session folder to write.")
                   ] = None,
    format_: Annotated[list[str] | None, typer.Option(
        "--format", "-f", help="Force a format: NAME for every file or FILE=NAME for one "
        "(repeatable; see --list-formats).")] = None,
    seed: Annotated[str | None, typer.Option(
        "--seed", help="Seed hologram pose in the world (REP-103): x,y,z in m and yaw in "
        "degrees about z, e.g. 1.2,0.4,0,90.")] = None,
    seed_file: Annotated[Path | None, typer.Option(
        "--seed-file", help="Seed pose file (TOML or JSON, see docs/ingest.md).")] = None,
    robot: Annotated[str | None, typer.Option(
        "--robot", help="Robot at the seed: built-in name (kr5_arc) or a URDF path.")] = None,
    joints: Annotated[str | None, typer.Option(
        "--joints", "-j", help="Robot joint values at seed time, comma-separated (rad, or "
        "degrees with --deg).")] = None,
    deg: Annotated[bool, typer.Option("--deg", help="--joints are in degrees.")] = False,
    units: Annotated[list[str] | None, typer.Option(
        "--units", help="Override the length unit: m, cm or mm, for every file or "
        "FILE=UNIT for one (repeatable).")] = None,
    up_axis: Annotated[list[str] | None, typer.Option(
        "--up-axis", help="Override the up axis: y (headset, right-handed) or z (REP-103), "
        "for every file or FILE=AXIS for one (repeatable).")] = None,
    source_frame: Annotated[list[str] | None, typer.Option(
        "--source-frame", help="Override the frame convention: rep103, yup_rh (HoloLens, "
        "OpenXR, WebXR) or unity (left-handed), for every file or FILE=FRAME for one "
        "(repeatable).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing --out folder."
                                        )] = False,
    list_formats: Annotated[bool, typer.Option("--list-formats",
                                               help="List the input formats and exit.")
                            ] = False,
    package_path: PackagePathOpt = None,
    config: ConfigOpt = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Turn headset recordings (spatial mesh, hands, head) into a canonical session."""
    if not list_formats:
        if not files:
            raise typer.BadParameter("give the recordings to ingest (FILES...)")
        if out is None:
            raise typer.BadParameter("--out DIR is required")
    seed_values = parse_floats(seed, "--seed") if seed is not None else None
    if seed_values is not None and len(seed_values) != 4:
        raise typer.BadParameter(f"--seed takes x,y,z,yaw (4 numbers), got {len(seed_values)}")
    if seed_values is not None and seed_file is not None:
        raise typer.BadParameter("give --seed or --seed-file, not both")
    joint_values = parse_floats(joints, "--joints") if joints is not None else None
    given = files or []
    overrides = {key: _per_file(option, values, given) for key, option, values in (
        ("format", "--format", format_), ("units", "--units", units),
        ("up_axis", "--up-axis", up_axis), ("source_frame", "--source-frame", source_frame))}

    def body() -> None:
        from hgcli.config import load_section, replace_checked
        from hgcli.console import print_json, stdout_console
        from hgcli.session.formats import IMPORTERS
        from hgcli.session.ingest import InputFile
        from hgcli.session.ingest import ingest as run_ingest
        from hgcli.session.ingest_config import IngestConfig
        from hgcli.session.ingest_report import formats_list, formats_table, summary_tables

        if list_formats:
            if json_out:
                print_json(formats_list(IMPORTERS))
            else:
                stdout_console().print(formats_table(IMPORTERS))
            return
        cfg = replace_checked(
            load_section(IngestConfig, config, "ingest"), "ingest",
            robot=robot, joints_at_seed=joint_values, joints_in_degrees=deg or None,
            seed=seed_values, seed_file=str(seed_file) if seed_file else None,
            **{key: everywhere for key, (everywhere, _) in overrides.items()},
            package_paths=[str(p) for p in package_path] if package_path else None,
        )
        inputs = [InputFile(f, **{key: one.get(f) for key, (_, one) in overrides.items()})
                  for f in given]
        assert out is not None
        result = run_ingest(inputs, cfg, out, overwrite=force, created_by="hgcli ingest")
        if json_out:
            print_json(result.summary)
            return
        console = stdout_console()
        for table in summary_tables(result.summary):
            console.print(table)

    guarded(body, lock=None if list_formats else out, wait=wait, new=True)


@app.command()
def simulate(
    out: Annotated[Path, typer.Argument(help="Session directory to write.", show_default=False)],
    robot: Annotated[str | None, typer.Option(
        help="Built-in robot name or URDF path. (default: kr5_arc)")] = None,
    scenario: Annotated[str | None, typer.Option(
        help="Built-in scenario: push-a1, push-a3-forearm, drag-tool, two-hands, dropouts, "
             "stress. (default: push-a1)")] = None,
    script: Annotated[Path | None, typer.Option(
        help="TOML gesture script (docs/simulate.md); replaces --scenario.")] = None,
    duration_s: Annotated[float | None, typer.Option(
        help="Recording length, s (0 = the scenario's own). (default: 0)")] = None,
    seed_rng: Annotated[int | None, typer.Option(
        help="Seed of every random draw (same seed, same bytes). (default: 0)")] = None,
    base_pose: Annotated[str | None, typer.Option(
        help="True robot base pose 'x,y,z,yaw': m, m, m, deg. (default: 0,0,0,0)")] = None,
    joints_deg: Annotated[str | None, typer.Option(
        help="Joint state at seed time, comma-separated, deg (m for prismatic). "
             "(default: KUKA home 0,-90,90,0,0,0)")] = None,
    seed_error: Annotated[str | None, typer.Option(
        help="Seed hologram error 'metres,degrees': offset in a random horizontal "
             "direction, m, and yaw, deg. (default: 0.05,10)")] = None,
    table: Annotated[bool | None, typer.Option(
        "--table/--no-table", help="A table beside the robot. (default: on)")] = None,
    table_distance_m: Annotated[float | None, typer.Option(
        help="Gap between robot and table edge, m. (default: 0.3)")] = None,
    table_size: Annotated[str | None, typer.Option(
        help="Table 'length,depth,height', m. (default: 1.2,0.7,0.75)")] = None,
    walls: Annotated[bool | None, typer.Option(
        "--walls/--no-walls", help="Two walls behind and right of the robot. "
             "(default: on)")] = None,
    wall_distance_m: Annotated[float | None, typer.Option(
        help="Distance from the robot base to each wall, m. (default: 1.6)")] = None,
    clutter: Annotated[int | None, typer.Option(
        help="Count of boxes on the floor and the table (count). (default: 3)")] = None,
    tool: Annotated[bool | None, typer.Option(
        "--tool/--no-tool", help="A welding torch on the flange that the robot model "
             "lacks. (default: on)")] = None,
    cables: Annotated[bool | None, typer.Option(
        "--cables/--no-cables", help="A cable bundle along the arm that the model lacks. "
             "(default: on)")] = None,
    density: Annotated[str | None, typer.Option(
        help="Spatial mesh density: big (1,240,000 triangles/m³, 256,000 samples), small "
             "(1,000 triangles/m³, 16,000 samples) or custom. (default: small)")] = None,
    triangles_per_m3: Annotated[float | None, typer.Option(
        help="Requested triangles per m³ (HoloLens level of detail; 0 = preset). "
             "(default: 0)")] = None,
    samples: Annotated[int | None, typer.Option(
        help="Points per mesh for registration, count (0 = preset). (default: 0)")] = None,
    voxel_m: Annotated[float | None, typer.Option(
        help="Re-meshing grid spacing, m (0 = from the density). (default: 0)")] = None,
    min_voxel_m: Annotated[float | None, typer.Option(
        help="Finest grid a headset resolves, m (clamps big). (default: 0.01)")] = None,
    region_margin_m: Annotated[float | None, typer.Option(
        help="Meshed space beyond the robot's reach, m. (default: 0.6)")] = None,
    vertex_noise_m: Annotated[float | None, typer.Option(
        help="Vertex noise, standard deviation per axis, m. (default: 0.004)")] = None,
    outlier_fraction: Annotated[float | None, typer.Option(
        help="Floating outlier triangles, fraction of the triangle count (0–0.5). "
             "(default: 0.01)")] = None,
    occlusion: Annotated[bool | None, typer.Option(
        "--occlusion/--no-occlusion", help="Holes where no scan viewpoint saw the "
             "surface. (default: on)")] = None,
    scan_viewpoints: Annotated[int | None, typer.Option(
        help="Head positions the cell was scanned from, count. (default: 12)")] = None,
    scan_radius_m: Annotated[float | None, typer.Option(
        help="Distance of the scan path from the robot base, m. (default: 2.0)")] = None,
    scan_arc_deg: Annotated[float | None, typer.Option(
        help="Arc of the scan path around the robot's front, deg. (default: 220)")] = None,
    head_height_m: Annotated[float | None, typer.Option(
        help="Headset height above the floor, m. (default: 1.65)")] = None,
    depth_range_m: Annotated[float | None, typer.Option(
        help="Farthest surface the depth camera meshes, m. (default: 3.5)")] = None,
    scan_model: Annotated[str | None, typer.Option(
        help="How the spatial mesh is made: sdf (the solids re-meshed) or tsdf (depth "
             "frames with time-of-flight noise fused in a TSDF, as a headset does). "
             "(default: sdf)")] = None,
    tsdf_voxel_m: Annotated[float | None, typer.Option(
        help="TSDF voxel of --scan-model tsdf, m. (default: 0.01)")] = None,
    hand_rate_hz: Annotated[float | None, typer.Option(
        help="Hand and head tracking rate, Hz (30 or 60). (default: 30)")] = None,
    hands: Annotated[int | None, typer.Option(
        help="Tracked hands, count: 1 (right) or 2 (0 = the scenario's own). "
             "(default: 0)")] = None,
    control_point: Annotated[str | None, typer.Option(
        help="Hand point placed on the grasped surface: palm, index_tip or pinch. "
             "(default: palm)")] = None,
    pinch: Annotated[bool | None, typer.Option(
        "--pinch/--no-pinch", help="Pinch (thumb and index tips together) while in "
             "contact. (default: off)")] = None,
    grasp_offset_m: Annotated[float | None, typer.Option(
        help="Control point's distance off the link surface, m. (default: 0.02)")] = None,
    zone_clearance_m: Annotated[float | None, typer.Option(
        help="Grasp at least this far outside the convex hulls of links farther out, m "
             "(so 'most distal link wins' picks the grasped one). (default: 0.07)")] = None,
    approach: Annotated[str | None, typer.Option(
        help="How the hand meets the link: side (surface across the motion, the approach "
             "moves no joint) or push (palm against the motion). (default: side)")] = None,
    hand_noise_m: Annotated[float | None, typer.Option(
        help="Slow hand-tracking error (drift), std per axis, m. (default: 0.005)")] = None,
    hand_jitter_m: Annotated[float | None, typer.Option(
        help="Frame-to-frame joint jitter, std per axis, m. (default: 0.002)")] = None,
    hand_noise_tau_s: Annotated[float | None, typer.Option(
        help="Correlation time of the slow error, s. (default: 0.8)")] = None,
    latency_ms: Annotated[float | None, typer.Option(
        help="Tracking latency: frame t shows the hand at t − latency, ms. "
             "(default: 40)")] = None,
    time_jitter_ms: Annotated[float | None, typer.Option(
        help="Frame time stamps move by up to ± this much (uniform), ms. "
             "(default: 0)")] = None,
    dropout_rate_per_min: Annotated[float | None, typer.Option(
        help="Short dropouts per minute (away from the robot). (default: 2)")] = None,
    dropout_short_s: Annotated[str | None, typer.Option(
        help="Short dropout length range 'min,max', s. (default: 0.05,0.25)")] = None,
    long_dropout_rate_per_min: Annotated[float | None, typer.Option(
        help="Long dropouts per minute. (default: 0.3)")] = None,
    dropout_long_s: Annotated[str | None, typer.Option(
        help="Long dropout length range 'min,max', s. (default: 0.5,2)")] = None,
    near_robot_factor: Annotated[float | None, typer.Option(
        help="Dropout rate factor while a hand touches the robot (ratio). "
             "(default: 3)")] = None,
    dark_surface_factor: Annotated[float | None, typer.Option(
        help="Further dropout factor on dark links: base, flange, tool (ratio). "
             "(default: 3)")] = None,
    glitch_rate_per_min: Annotated[float | None, typer.Option(
        help="Glitch frames (the hand jumps) per minute. (default: 1)")] = None,
    glitch_size_m: Annotated[float | None, typer.Option(
        help="Typical glitch jump, m. (default: 0.15)")] = None,
    invalid_joint_fraction: Annotated[float | None, typer.Option(
        help="Share of single joints flagged invalid in tracked frames (fraction). "
             "(default: 0.002)")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace OUT if it exists.")] = False,
    config: ConfigOpt = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Write a synthetic session of a robot cell, with ground truth.

    A headset-like spatial mesh of the robot in a cell (floor, walls, a table, clutter,
    a torch and cables the model lacks), OpenXR hands doing the scenario's gestures with
    noise, latency, dropouts and glitches, and ground_truth.toml with the true base
    pose, contacts, dropouts, joint trajectory and target path. Every parameter is also
    a key of the 'simulate' section of a --config file.
    """
    given: dict[str, Any] = {
        "robot": robot, "scenario": scenario, "script": str(script) if script else None,
        "duration_s": duration_s, "seed_rng": seed_rng, "table": table,
        "table_distance_m": table_distance_m, "walls": walls,
        "wall_distance_m": wall_distance_m, "clutter": clutter, "tool": tool,
        "cables": cables, "scan_model": scan_model, "tsdf_voxel_m": tsdf_voxel_m,
        "density": density, "triangles_per_m3": triangles_per_m3,
        "samples": samples, "voxel_m": voxel_m, "min_voxel_m": min_voxel_m,
        "region_margin_m": region_margin_m, "vertex_noise_m": vertex_noise_m,
        "outlier_fraction": outlier_fraction, "occlusion": occlusion,
        "scan_viewpoints": scan_viewpoints, "scan_radius_m": scan_radius_m,
        "scan_arc_deg": scan_arc_deg, "head_height_m": head_height_m,
        "depth_range_m": depth_range_m, "hand_rate_hz": hand_rate_hz, "hands": hands,
        "control_point": control_point, "pinch": pinch, "grasp_offset_m": grasp_offset_m,
        "zone_clearance_m": zone_clearance_m, "approach": approach,
        "hand_noise_m": hand_noise_m, "hand_jitter_m": hand_jitter_m,
        "hand_noise_tau_s": hand_noise_tau_s, "latency_ms": latency_ms,
        "time_jitter_ms": time_jitter_ms,
        "dropout_rate_per_min": dropout_rate_per_min,
        "long_dropout_rate_per_min": long_dropout_rate_per_min,
        "near_robot_factor": near_robot_factor, "dark_surface_factor": dark_surface_factor,
        "glitch_rate_per_min": glitch_rate_per_min, "glitch_size_m": glitch_size_m,
        "invalid_joint_fraction": invalid_joint_fraction,
    }
    for name, text, count in (("base_pose", base_pose, 4), ("seed_error", seed_error, 2),
                              ("table_size", table_size, 3),
                              ("dropout_short_s", dropout_short_s, 2),
                              ("dropout_long_s", dropout_long_s, 2),
                              ("joints_deg", joints_deg, 0)):
        if text is not None:
            values = parse_floats(text, "--" + name.replace("_", "-"))
            if count and len(values) != count:
                raise typer.BadParameter(f"--{name.replace('_', '-')} takes {count} "
                                         f"comma-separated numbers, got {text!r}")
            given[name] = values
    argv = " ".join(["hgcli", *sys.argv[1:]]) if sys.argv and "simulate" in sys.argv else None

    def body() -> None:
        import time

        from hgcli.config import load_section, replace_checked
        from hgcli.console import print_json, stdout_console
        from hgcli.sim import SimulateConfig
        from hgcli.sim import simulate as run_simulate
        from hgcli.sim.report import summary, summary_table

        cfg = replace_checked(load_section(SimulateConfig, config, "simulate"), "simulate",
                              **given)
        t0 = time.perf_counter()
        path = run_simulate(cfg, out, overwrite=force, created_by=argv)
        info = summary(path, time.perf_counter() - t0)
        if json_out:
            print_json(info)
        else:
            stdout_console().print(summary_table(info))

    guarded(body, lock=out, wait=wait, new=True)


@app.command()
def register(
    session: Annotated[Path, typer.Argument(metavar="SESSION", help="Session directory.",
                                            show_default=False)],
    method: Annotated[str | None, typer.Option(
        "--method", help="seeded (ICP from the seed hologram), global (no seed needed) or "
                         "auto (seeded, global when that fails; the default).")] = None,
    density: Annotated[str | None, typer.Option(
        "--density", help="Samples drawn from the spatial mesh: big (256,000) or small "
                          "(16,000), the paper's presets. Default: big.")] = None,
    samples: Annotated[int | None, typer.Option(
        "--samples", help="Explicit sample count (overrides --density).", min=1)] = None,
    robot: Annotated[str | None, typer.Option(
        "--robot", help="Robot to register instead of the session's: built-in name or URDF "
                        "path (e.g. with real .stl/.dae meshes).")] = None,
    package_path: PackagePathOpt = None,
    config: ConfigOpt = None,
    max_rms: Annotated[float | None, typer.Option(
        "--max-rms", help="Fail (exit 1) when the paper's RMS metric exceeds this (m).")] = None,
    min_fitness: Annotated[float | None, typer.Option(
        "--min-fitness", help="Fail (exit 1) when fitness is below this (0..1). Without "
                              "it the verdict gates on the fitness over the part of the "
                              "robot the scan shows.")] = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Find the robot in the session's spatial mesh (robot_base2world).

    Writes registration.toml into the session (with the effective config); exits 1 when
    the robot cannot be registered confidently or a --max-rms / --min-fitness gate fails.
    """
    if method is not None and method not in ("seeded", "global", "auto"):
        raise typer.BadParameter(f"--method must be seeded, global or auto, got {method!r}")
    if density is not None and density not in ("big", "small"):
        raise typer.BadParameter(f"--density must be big or small, got {density!r}")

    def body() -> None:
        from hgcli.config import load_section, replace_checked
        from hgcli.console import print_json, stderr_console, stdout_console
        from hgcli.registration import RegisterConfig, register_session
        from hgcli.registration.report import registration_dict, registration_table
        from hgcli.session.artifacts import save_registration

        cfg = load_section(RegisterConfig, config, "register")
        cfg = replace_checked(cfg, "register", method=method, density=density,
                              samples=samples, max_rms_m=max_rms, min_fitness=min_fitness)
        model = _load(robot, package_path, None) if robot else None
        reg = register_session(session, cfg, robot=model)
        path = save_registration(session, reg)
        if json_out:
            print_json(registration_dict(reg, path=path))
        else:
            stdout_console().print(registration_table(reg, path=path))
        if not reg.success:
            reasons = "; ".join(reg.verdict.get("reasons", [])) or "the pose is not trusted"
            stderr_console().print(f"[bold red]error:[/] could not register: {reasons}",
                                   highlight=False, soft_wrap=True)
            raise typer.Exit(code=1)

    guarded(body, lock=session, wait=wait)


@app.command()
def guide(
    session: Annotated[Path, typer.Argument(metavar="SESSION", help="Session directory.",
                                            show_default=False)],
    gain: Annotated[float | None, typer.Option("--gain", help="Robot motion per hand "
                                               "motion (default 1).")] = None,
    control_point: Annotated[str | None, typer.Option(
        "--control-point", help="Hand point that holds a link: palm, index_tip or pinch.")]
        = None,
    engage: Annotated[str | None, typer.Option(
        "--engage", help="touch (inside a zone) or pinch (inside and pinching).")] = None,
    rate: Annotated[float | None, typer.Option(
        "--rate", help="Controller rate in Hz: 250 (KUKA RSI, 4 ms) or 83.33 (12 ms).")]
        = None,
    base_pose: Annotated[str | None, typer.Option(
        "--base-pose", help="Robot base in world as x,y,z,yaw (m, m, m, degrees) instead "
                            "of the session's registration.")] = None,
    robot: Annotated[str | None, typer.Option(
        "--robot", help="Robot (built-in name or URDF) instead of the session's.")] = None,
    package_path: PackagePathOpt = None,
    mode: Annotated[str | None, typer.Option(
        "--mode", help="joint (the paper's decomposition), ee (the grasped point follows "
                       "the hand), auto (ee on the tool, joint elsewhere).")] = None,
    orientation: Annotated[str | None, typer.Option(
        "--orientation", help="End-effector drag: hold the tool's orientation, or follow "
                              "the hand's rotation.")] = None,
    collision: Annotated[bool | None, typer.Option(
        "--collision/--no-collision", help="Slow and stop motion that would bring a link "
        "within the margin of the scanned cell or another link.", show_default=False)] = None,
    gain_gesture: Annotated[bool | None, typer.Option(
        "--gain-gesture/--no-gain-gesture", help="Set the gain online with the free hand's "
        "thumb-index pinch (docs/realtime.md).", show_default=False)] = None,
    realtime: Annotated[bool, typer.Option(
        "--realtime", help="Process frames as they arrive and command at the controller "
                           "rate (paced replay of the session, or --stream).")] = False,
    stream: Annotated[str | None, typer.Option(
        "--stream", help="Live hand input for --realtime: stdin, udp://HOST:PORT, a file "
                         "of CSV / JSON lines, or hl2ss://HOST[:PORT] (HoloLens 2).")] = None,
    speed: Annotated[float, typer.Option(
        "--speed", help="Replay pace for --realtime without --stream (1 = real time).")]
        = 1.0,
    mcap: Annotated[Path | None, typer.Option(
        "--mcap", help="With --realtime: write the commands to this MCAP file as they go "
                       "out (readable while it grows).")] = None,
    connect: Annotated[str | None, typer.Option(
        "--connect", help="With --realtime: show the robot live in a rerun viewer, e.g. "
                          "rerun+http://127.0.0.1:9876/proxy.")] = None,
    duration: Annotated[float, typer.Option(
        "--duration", help="With --realtime: stop after this many seconds (0: when the "
                           "input ends).")] = 0.0,
    idle_timeout: Annotated[float, typer.Option(
        "--idle-timeout", help="With --stream: end after this many seconds without a "
                               "line (0: never; end of input ends it).")] = 0.0,
    priority: Annotated[int, typer.Option(
        "--priority", help="With --realtime: run under Linux SCHED_FIFO at this priority "
                           "(1-99, as robot drivers do; needs the right to). 0: normal.")]
        = 0,
    rsi: Annotated[str | None, typer.Option(
        "--rsi", metavar="ADDR:PORT", help="With --realtime: command a KUKA robot over RSI, "
        "on its clock, from its measured joints (docs/drive.md).")] = None,
    unsafe_speed: Annotated[bool, typer.Option(
        "--unsafe-speed", help="Allow [guide] cartesian_speed_limit_m_s above the 0.25 m/s "
        "of hand guiding (reported, recorded, and refused by export without --force).")]
        = False,
    config: ConfigOpt = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Turn the recorded hands into joint commands for the registered robot."""
    if rsi is not None:
        realtime = True
    pose = None
    if base_pose is not None:
        pose = parse_floats(base_pose, "--base-pose")
        if len(pose) != 4:
            raise typer.BadParameter("--base-pose takes x,y,z,yaw (4 numbers)")
    if stream is not None:
        realtime = True
    if not realtime and (mcap is not None or connect is not None or duration or priority):
        raise typer.BadParameter("--mcap, --connect, --duration and --priority need "
                                 "--realtime")
    for value, name, choices in ((mode, "--mode", ("joint", "ee", "auto")),
                                 (orientation, "--orientation", ("hold", "follow"))):
        if value is not None and value not in choices:
            raise typer.BadParameter(f"{name} takes {' or '.join(choices)}, got {value!r}")

    def body() -> None:
        import math

        from hgcli.config import (
            config_to_dict,
            load_config_file,
            replace_checked,
            section_from_mapping,
        )
        from hgcli.console import print_json, stdout_console
        from hgcli.errors import GuidanceError
        from hgcli.frames import xyz_yaw_to_transform
        from hgcli.guidance import GuideConfig, guide_session
        from hgcli.session.artifacts import save_trajectory

        # The override joins the file's keys before they are checked: a limit above hand
        # guiding is refused when the section is built.
        section = {**load_config_file(config).get("guide", {}),
                   **({"unsafe_speed": True} if unsafe_speed else {})}
        cfg = replace_checked(section_from_mapping(GuideConfig, section, "guide"), "guide",
                              gain=gain, control_point=control_point, engage=engage,
                              rate_hz=rate, mode=mode)
        nested = config_to_dict(cfg)
        cfg = replace_checked(
            cfg, "guide",
            ee={**nested["ee"], "orientation": orientation} if orientation else None,
            collision={**nested["collision"], "enabled": collision}
            if collision is not None else None,
            scaling={**nested["scaling"], "gesture": gain_gesture}
            if gain_gesture is not None else None)
        b2w = None
        if pose is not None:
            b2w = xyz_yaw_to_transform(pose[0], pose[1], pose[2], math.radians(pose[3]))
        model = _load(robot, package_path, None) if robot else None
        from hgcli.robot.model import HAND_GUIDING_SPEED_M_S

        if cfg.cartesian_speed_limit_m_s > HAND_GUIDING_SPEED_M_S and cfg.unsafe_speed:
            from hgcli.console import stderr_console

            stderr_console().print(
                f"[bold red]UNSAFE SPEED:[/] the Cartesian limit is "
                f"{cfg.cartesian_speed_limit_m_s * 1e3:.0f} mm/s, above the "
                f"{HAND_GUIDING_SPEED_M_S * 1e3:.0f} mm/s of hand guiding (--unsafe-speed; "
                "recorded in the trajectory, export refuses it without --force)",
                highlight=False, soft_wrap=True)
        _compile_first(cfg.mode, cfg.collision.enabled, realtime)
        if realtime:
            from hgcli.guidance.realtime import (
                RealtimeOptions,
                RealtimeStoppedError,
                check_stream,
                report_lines,
                run_realtime,
            )

            opts = RealtimeOptions(source=stream or "session", speed=speed, mcap=mcap,
                                   connect=connect, duration_s=duration,
                                   idle_timeout_s=idle_timeout, priority=priority)
            from hgcli.console import stderr_console

            # A bridge feeding a live stream waits for this line on stderr.
            err = stderr_console()
            live_input = stream is not None and (stream == "stdin"
                                                 or stream.startswith("udp://"))
            make_clock = None
            if rsi is not None:
                from hgcli.live.rsi.drive import DriveOptions
                from hgcli.live.rsi.endpoint import EndpointOptions, parse_address
                from hgcli.live.rsi.guide_link import RsiClock

                host, port = parse_address(rsi)
                link = DriveOptions(endpoint=EndpointOptions(host=host, port=port,
                                                             cycle_s=cfg.cycle_ns * 1e-9),
                                    priority=priority)

                def make_clock(robot: Any, zones: Any) -> Any:
                    return RsiClock(robot, zones, link, record_dir=session)

            feed = None
            if stream is not None and stream.startswith("hl2ss://"):
                from hgcli.live.hl2ss import Hl2ssFeed

                feed, live_input = Hl2ssFeed(stream, idle_timeout_s=idle_timeout), True
            try:
                live = run_realtime(session, cfg, opts, base2world=b2w, robot=model,
                                    on_ready=(lambda line: err.print(line, highlight=False))
                                    if live_input or rsi is not None else None,
                                    make_clock=make_clock, feed=feed)
            except RealtimeStoppedError as stopped:  # what went out is kept, whatever ended it
                sent = save_trajectory(session, stopped.result.trajectory)
                raise GuidanceError(f"{stopped.message}; the "
                                    f"{len(stopped.result.trajectory.t_ns)} commands sent "
                                    f"are saved in {sent}") from None
            path = save_trajectory(session, live.trajectory)
            if json_out:
                print_json({"trajectory": str(path), **live.report})
            else:
                console = stdout_console()
                for line in report_lines(live.report, path):
                    console.print(line, highlight=False)
            check_stream(live.report)
            return
        traj = guide_session(session, cfg, base2world=b2w, robot=model)
        path = save_trajectory(session, traj)
        info = {"trajectory": str(path), **traj.summary}
        if json_out:
            print_json(info)
            return
        from hgcli.guidance.report import summary_table

        stdout_console().print(summary_table(traj, path))

    guarded(body, lock=session, wait=wait)


@app.command()
def live(
    out: Annotated[Path, typer.Argument(metavar="OUT", help="New folder for the live "
                                        "session (hands, head, mesh, seed, trajectory).",
                                        show_default=False)],
    start: Annotated[Path, typer.Option(
        "--from", help="Session to start from: robot, joint state, spatial mesh and "
                       "registration.", show_default=False)],
    base_pose: Annotated[str | None, typer.Option(
        "--base-pose", help="Robot base in world as x,y,z,yaw (m, m, m, degrees) instead "
                            "of the starting session's registration.")] = None,
    robot: Annotated[str | None, typer.Option(
        "--robot", help="Robot (built-in name or URDF) instead of the session's.")] = None,
    package_path: PackagePathOpt = None,
    mode: Annotated[str | None, typer.Option(
        "--mode", help="joint, ee or auto (as for guide).")] = None,
    collision: Annotated[bool | None, typer.Option(
        "--collision/--no-collision", help="Slow and stop motion near the scanned cell.",
        show_default=False)] = None,
    host: Annotated[str | None, typer.Option(
        "--host", help="Address to serve on (default: all, or 127.0.0.1 with --http).")]
        = None,
    port: Annotated[int, typer.Option("--port", help="Port to serve on.")] = 8443,
    http: Annotated[bool, typer.Option(
        "--http", help="Plain HTTP (a browser on this machine only: WebXR needs HTTPS "
                       "elsewhere).")] = False,
    duration: Annotated[float, typer.Option(
        "--duration", help="Stop after this many seconds (0: at Ctrl-C).")] = 0.0,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Serve the headset page: its hands drive the robot live, recorded as a session."""
    pose = parse_floats(base_pose, "--base-pose") if base_pose is not None else None
    if pose is not None and len(pose) != 4:
        raise typer.BadParameter("--base-pose takes x,y,z,yaw (4 numbers)")
    if mode is not None and mode not in ("joint", "ee", "auto"):
        raise typer.BadParameter(f"--mode takes joint, ee or auto, got {mode!r}")

    def body() -> None:
        import math

        from hgcli.config import config_to_dict, load_section, replace_checked
        from hgcli.console import print_json, stderr_console, stdout_console
        from hgcli.frames import xyz_yaw_to_transform
        from hgcli.guidance import GuideConfig
        from hgcli.guidance.realtime import RealtimeOptions, report_lines
        from hgcli.live.web.run import run_live
        from hgcli.live.web.tls import lan_address, server_context

        cfg = replace_checked(load_section(GuideConfig, config, "guide"), "guide", mode=mode)
        if collision is not None:
            cfg = replace_checked(cfg, "guide", collision={
                **config_to_dict(cfg)["collision"], "enabled": collision})
        b2w = (xyz_yaw_to_transform(pose[0], pose[1], pose[2], math.radians(pose[3]))
               if pose is not None else None)
        bind = host or ("127.0.0.1" if http else "0.0.0.0")
        shown = lan_address() if bind == "0.0.0.0" else bind
        err = stderr_console()
        result = run_live(out, start, cfg, RealtimeOptions(duration_s=duration),
                          base2world=b2w, robot=_load(robot, package_path, None)
                          if robot else None, host=bind, port=port,
                          ssl_context=None if http else server_context(shown),
                          on_ready=lambda url: err.print(
                              f"open {url.replace(bind, shown, 1)} on the headset "
                              "(Ctrl-C ends)", highlight=False))
        if json_out:
            print_json({"session": str(result.session), **result.report})
            return
        console = stdout_console()
        for line in report_lines(result.report, result.session / "trajectory.toml"):
            console.print(line, highlight=False)

    guarded(body, reads=start)


@app.command()
def replay(
    session: SessionArg,
    save: Annotated[Path | None, typer.Option(
        "--save", help="Write an .rrd here (default: SESSION/replay.rrd when neither "
        "--connect nor --spawn is given).")] = None,
    connect: Annotated[str | None, typer.Option(
        "--connect", help="Stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy."
        )] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="Start a local rerun viewer and "
                                        "stream to it.")] = False,
    config: ConfigOpt = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Replay a session and its results into rerun (.rrd or a live viewer)."""

    def body() -> None:
        import os

        from hgcli.config import load_section
        from hgcli.console import print_json, stdout_console
        from hgcli.io.config import ReplayConfig
        from hgcli.io.rerun_replay import replay_session
        from hgcli.io.tables import replay_lines

        # rerun logs a failing sink in lines of its own; the replay reads its file back
        # and says what went wrong in one (rerun reads RUST_LOG when it is imported)
        if not _state["debug"]:
            os.environ.setdefault("RUST_LOG", "off")

        cfg = load_section(ReplayConfig, config, "replay")
        result = replay_session(session, save=save, connect=connect, spawn=spawn, cfg=cfg)
        if json_out:
            print_json(result.to_dict())
            return
        console = stdout_console()
        for line in replay_lines(result.to_dict()):
            console.print(line, highlight=False)

    guarded(body, lock=session, wait=wait)


@app.command()
def export(
    session: Annotated[Path | None, typer.Argument(metavar="SESSION", help="Session folder.",
                                                   show_default=False)] = None,
    format_: Annotated[str, typer.Option("--format", "-f",
                                         help="mcap, rosbag2 or rosbag1.")] = "mcap",
    target: Annotated[str | None, typer.Option(
        "--target", help="Driver profile: ros1-rsi, ros2-kuka-drivers, ros2-jtc or a profile "
        ".toml (see --list-targets); default ros1-rsi for rosbag1, else ros2-jtc.")] = None,
    list_targets: Annotated[bool, typer.Option("--list-targets", help="Describe the driver "
                                               "profiles and exit.")] = False,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output file (rosbag2: "
                                             "folder); default SESSION/exports/.")] = None,
    start_time: Annotated[str | None, typer.Option(
        "--start-time", help="Wall-clock time of the recording's start: ns since the epoch "
        "or ISO 8601 (default: the recording's own, else now).")] = None,
    rate_check: Annotated[str | None, typer.Option(
        "--rate-check", help="Controller cycle to check against: 4ms (RSI) or 12ms "
        "(default: the target's).")] = None,
    storage: Annotated[str, typer.Option("--storage", help="rosbag2 storage: mcap or "
                                         "sqlite3.")] = "mcap",
    compression: Annotated[str, typer.Option("--compression", help="rosbag1 chunks: lz4, "
                                             "bz2 or none.")] = "lz4",
    force: Annotated[bool, typer.Option("--force", help="Export even when the trajectory "
                                        "breaks the robot's limits.")] = False,
    measured: Annotated[bool, typer.Option(
        "--measured", help="Also write the joints the robot measured (the session's drive "
        "record) as /measured/joint_states.")] = False,
    config: ConfigOpt = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Export the trajectory and the scene as MCAP, ROS 2 or ROS 1 bags."""
    from hgcli.io.export import CYCLES_S, FORMATS
    from hgcli.io.rosbag_export import COMPRESSIONS, STORAGES

    if list_targets:
        from hgcli.console import print_json, stdout_console
        from hgcli.io.profiles import BUILTIN_PROFILES
        from hgcli.io.tables import profiles_table

        profiles = [p.to_dict() for p in BUILTIN_PROFILES.values()]
        if json_out:
            print_json({"targets": profiles})
        else:
            stdout_console().print(profiles_table(profiles))
        return
    if session is None:
        raise typer.BadParameter("missing the SESSION argument", param_hint="SESSION")
    if format_ not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}, got "
                                 f"{format_!r}")
    if rate_check is not None and rate_check not in CYCLES_S:
        raise typer.BadParameter(f"--rate-check must be 4ms or 12ms, got {rate_check!r}")
    if storage not in STORAGES:
        raise typer.BadParameter(f"--storage must be mcap or sqlite3, got {storage!r}")
    if compression not in COMPRESSIONS:
        raise typer.BadParameter(f"--compression must be lz4, bz2 or none, got {compression!r}")
    session_dir = session

    def body() -> None:
        from hgcli.config import load_section
        from hgcli.console import print_json, stdout_console
        from hgcli.io.config import ExportConfig
        from hgcli.io.export import export_session, parse_start_time
        from hgcli.io.tables import export_tables

        cfg = load_section(ExportConfig, config, "export")
        start = parse_start_time(start_time) if start_time is not None else None
        options: dict[str, Any] = {"target": target, "storage": storage,
                                   "compression": compression, "measured": measured}
        report = export_session(session_dir, [format_], out=out, start_ns=start,
                                cycle_s=CYCLES_S[rate_check] if rate_check else None,
                                force=force, cfg=cfg, **options)
        if json_out:
            print_json(report.to_dict())
            return
        console = stdout_console()
        for table in export_tables(report.to_dict()):
            console.print(table)

    guarded(body, lock=session, wait=wait)


@app.command()
def check(
    session: SessionArg,
    json_out: JsonOpt = False,
) -> None:
    """Hash every file of a session against the manifest and artifacts that list it.

    Stages trust a file whose size, times and inode are unchanged since it was last
    verified; this hashes every file regardless. Exits 1 when a file is missing or corrupt.
    """

    def body() -> None:
        from hgcli.console import print_json, stdout_console
        from hgcli.session.check import check_session

        result = check_session(session)
        if json_out:
            print_json(result.to_dict())
        else:
            from rich.markup import escape

            console = stdout_console()
            for where, f in result.files:
                state = "ok" if f.ok else f"[bold red]{escape(f.problem)}[/]"
                console.print(f"{escape(f.rel)} ({where}): {state}", highlight=False,
                              soft_wrap=True)
            for line in result.problems:
                console.print(f"[bold red]problem:[/] {escape(line)}", highlight=False,
                              soft_wrap=True)
            console.print(f"{escape(str(session))}: "
                          f"{'every file verified' if result.ok else 'NOT OK'}",
                          highlight=False, soft_wrap=True)
        if not result.ok:
            raise typer.Exit(code=1)

    guarded(body, reads=session)


@app.command()
def warmup(
    force: Annotated[bool, typer.Option("--force", help="Compile again even when the "
                                        "kernels are cached.")] = False,
    json_out: JsonOpt = False,
) -> None:
    """Compile every guidance kernel now (joint, ee, collision, real time), once per install.

    Run by 'sh dev.sh setup'; after a wheel install, run it once so that the first
    'guide' does not pay the compile time. The cache is beside the package when that is
    writable, else in the user's cache folder (or NUMBA_CACHE_DIR). The built-in robots
    are compiled into the robot cache too (XDG_CACHE_HOME/hgcli/robots).
    """

    def body() -> None:
        from hgcli.console import print_json, stdout_console
        from hgcli.guidance.warmup import GROUPS, fill_robot_cache
        from hgcli.live.web.protocol import warm as warm_headset_frames

        report = _compile(GROUPS, force)
        fill_robot_cache()
        warm_headset_frames()     # else the first `hgcli live` compiles it before serving
        if json_out:
            print_json(report.to_dict())
            return
        out = stdout_console()
        for group, seconds in report.seconds.items():
            out.print(f"compiled the {group} kernels in {seconds:.1f} s", highlight=False)
        done = "compiled" if report.groups else "already compiled"
        out.print(f"guidance kernels {done} (cache: {report.cache_dir})", highlight=False,
                  soft_wrap=True)

    guarded(body)


def _run_and_report(items: list[str], options: Any, jobs: int, scheduler: str | None,
                    json_out: bool) -> dict[str, Any]:
    from hgcli.batch import STAGES, run_batch
    from hgcli.config import load_section
    from hgcli.console import print_json, stdout_console
    from hgcli.guidance.config import GuideConfig
    from hgcli.io.tables import StageProgress, run_errors, run_table

    gcfg = load_section(GuideConfig, Path(options.config_path) if options.config_path
                        else None, "guide")
    _compile_first(gcfg.mode, gcfg.collision.enabled, False)
    stages = STAGES if options.run.replay else STAGES[:-1]
    if json_out:
        report = run_batch(items, options, jobs=jobs, scheduler=scheduler)
        print_json(report)
    else:
        with StageProgress([str(i) for i in items], stages) as bar:
            report = run_batch(items, options, jobs=jobs, scheduler=scheduler, progress=bar)
        console = stdout_console()
        console.print(run_table(report))
        for line in run_errors(report):
            console.print(line, highlight=False, soft_wrap=True)
    return report


@app.command()
def run(
    inputs: Annotated[list[Path], typer.Argument(
        metavar="SESSION|RECORDING...", help="Session folders, or raw recordings (a file, or "
        "a folder of files) to ingest first.", show_default=False)],
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1,
                                      help="Inputs processed in parallel processes.")] = 1,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="Run on an existing Dask cluster at this address "
        "(tcp://host:8786; needs the 'dask' extra and shared storage).")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Work on copies in this folder (needed for raw recordings); "
        "default: in place.")] = None,
    max_rms_m: Annotated[float | None, typer.Option(
        "--max-rms-m", help="Gate: registration RMS, m. [default: 0.01]")] = None,
    max_tracking_error_m: Annotated[float | None, typer.Option(
        "--max-tracking-error-m", help="Gate: 95th-percentile distance of the guided point "
        "from the true path (sessions with ground truth), m. [default: 0.05]")] = None,
    no_replay: Annotated[bool, typer.Option("--no-replay", help="Skip the rerun replay."
                                            )] = False,
    start_time: Annotated[str | None, typer.Option(
        "--start-time", help="Exports: wall-clock time of each recording's start, ns since "
        "the epoch or ISO 8601 (default: the recording's own, else now).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace results a previous run left "
                                        "in --out (never replaced otherwise).")] = False,
    base_pose: Annotated[str | None, typer.Option(
        "--base-pose", help="Guide from this robot base in world, x,y,z,yaw (m, m, m, "
                            "degrees), instead of the registration's.")] = None,
    config: ConfigOpt = None,
    wait: WaitOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Run the whole pipeline on sessions or raw recordings (batch-friendly).

    Exits 1 when any input fails a stage or a quality gate (registration RMS, tracking
    error, limit violations); the report lists each input.
    """

    def body() -> None:
        from hgcli.batch import RunConfig, RunOptions
        from hgcli.config import load_section, replace_checked

        pose = None if base_pose is None else tuple(parse_floats(base_pose, "--base-pose"))
        cfg = replace_checked(load_section(RunConfig, config, "run"), "run",
                              max_rms_m=max_rms_m, max_tracking_error_m=max_tracking_error_m,
                              replay=False if no_replay else None, base_pose=pose)
        import os

        # one input alone may use every core: its export formats and replay side by side
        alone = len(inputs) == 1 and scheduler is None
        from hgcli.io.export import parse_start_time

        options = RunOptions(str(config) if config else None, cfg, str(out) if out else None,
                             overwrite=force, workers=(os.cpu_count() or 1) if alone else 1,
                             start_ns=parse_start_time(start_time) if start_time else None,
                             wait=wait)
        report = _run_and_report([str(i) for i in inputs], options, jobs, scheduler, json_out)
        if not report["ok"]:
            raise typer.Exit(code=1)

    guarded(body)


@app.command()
def demo() -> None:
    """Run the whole pipeline on the shipped example session."""

    def body() -> None:
        from datetime import datetime

        from hgcli.batch import RunConfig, RunOptions, example_session
        from hgcli.console import stdout_console
        from hgcli.io.tables import demo_lines

        shipped = example_session()
        out = Path.cwd() / f"hgcli-demo-{datetime.now():%Y%m%d-%H%M%S}"
        console = stdout_console()
        console.print(f"hgcli demo: {shipped} (copied, never changed) → {out}",
                      highlight=False)
        import os

        options = RunOptions(None, RunConfig(), str(out), overwrite=False,
                             workers=os.cpu_count() or 1)
        report = _run_and_report([str(shipped)], options, 1, None, False)
        for line in demo_lines(report):
            console.print(line, highlight=False, soft_wrap=True)
        if not report["ok"]:
            raise typer.Exit(code=1)

    guarded(body)


# ---- live: RSI -------------------------------------------------------------------------
RsiOpt = Annotated[str, typer.Option("--rsi", metavar="ADDR:PORT", help="Listen for the "
                                     "robot's RSI packets here (its IP_NUMBER and PORT).",
                                     show_default=False)]


@app.command()
def drive(
    session: SessionArg,
    rsi: RsiOpt,
    sentype: Annotated[str, typer.Option("--sentype", help="The SENTYPE of the robot's "
                                         "ros_rsi_ethernet.xml.")] = "ImFree",
    cycle_ms: Annotated[float, typer.Option("--cycle-ms", help="The RSI cycle in ms.")] = 4.0,
    corr_limits: Annotated[str, typer.Option(
        "--corr-limits", help="The AXISCORR window of the robot's ros_rsi.rsi.xml: ± degrees "
                              "about the pose at connection, one number or six.")] = "90",
    following: Annotated[float, typer.Option(
        "--following-deg", help="Following error (command against AIPos) that stops.")] = 1.0,
    following_delay: Annotated[int, typer.Option(
        "--following-delay", help="Cycles AIPos lags behind AK beyond one.")] = 0,
    approach_scale: Annotated[float, typer.Option(
        "--approach-joint-scale", help="Share of joint speed for the approach.")] = 0.1,
    approach_speed: Annotated[float, typer.Option(
        "--approach-speed", help="Cartesian speed limit of the approach, m/s.")] = 0.05,
    connect_timeout: Annotated[float, typer.Option(
        "--connect-timeout", help="Seconds to wait for the robot's first packet.")] = 60.0,
    yes: Annotated[bool, typer.Option("--yes", help="Move without asking (scripts).")]
        = False,
    priority: Annotated[int, typer.Option(
        "--priority", help="Answer under Linux SCHED_FIFO at this priority (1-99; needs the "
                           "right to). 0: normal.")] = 0,
    json_out: JsonOpt = False,
) -> None:
    """Play the session's guided trajectory on a KUKA robot over RSI (docs/drive.md)."""
    limits = tuple(parse_floats(corr_limits, "--corr-limits"))
    if len(limits) not in (1, 6):
        raise typer.BadParameter("--corr-limits takes one number or six")

    def body() -> None:
        from hgcli.console import print_json, stderr_console, stdout_console
        from hgcli.live.rsi.drive import (
            DriveOptions,
            plan_lines,
            report_lines,
            run_drive,
        )
        from hgcli.live.rsi.endpoint import EndpointOptions, parse_address

        host, port = parse_address(rsi)
        opts = DriveOptions(
            endpoint=EndpointOptions(host=host, port=port, sentype=sentype,
                                     cycle_s=cycle_ms / 1e3, connect_timeout_s=connect_timeout),
            corr_limits_deg=limits, approach_velocity_scale=approach_scale,
            approach_speed_m_s=approach_speed, following_deg=following,
            following_delay=following_delay, priority=priority)
        err = stderr_console()

        def confirm(plan: Any) -> bool:
            for line in plan_lines(plan):
                err.print(line, highlight=False)
            return yes or typer.confirm("move the robot?", default=False, err=True)

        result = run_drive(session, opts, confirm,
                           on_status=lambda line: err.print(line, highlight=False))
        if json_out:
            print_json({"record": str(result.path), **result.report})
        else:
            console = stdout_console()
            for line in report_lines(result.report, result.path):
                console.print(line, highlight=False, soft_wrap=True)
        if result.fault is not None:
            from hgcli.errors import LiveError

            raise LiveError(f"stopped: {result.fault.message}",
                            hint=f"the robot braked to rest; the record is {result.path}")

    guarded(body, reads=session)


@app.command("rsi-sim")
def rsi_sim(
    target: Annotated[str, typer.Option("--target", metavar="ADDR:PORT",
                                        help="Where the PC listens.")] = "127.0.0.1:49152",
    cycle_ms: Annotated[float, typer.Option("--cycle-ms", help="The RSI cycle in ms.")] = 4.0,
    start: Annotated[str, typer.Option("--start", help="Start pose, six angles in degrees.")]
        = "0,-90,90,0,90,0",
    lag: Annotated[float, typer.Option("--lag", help="Axes follow AK as a first-order lag "
                                       "of this many cycles (0: at once).")] = 0.0,
    jitter_ms: Annotated[float, typer.Option("--jitter-ms", help="Send-time jitter, up to "
                                             "this many ms.")] = 0.0,
    drop: Annotated[float, typer.Option("--drop", help="Share of packets not sent.")] = 0.0,
    duplicate: Annotated[float, typer.Option("--duplicate", help="Share of packets sent "
                                             "twice.")] = 0.0,
    late: Annotated[float, typer.Option("--late", help="Share of answers that arrive after "
                                        "their cycle (late: the axes hold).")] = 0.0,
    ipoc_jump_at: Annotated[int, typer.Option("--ipoc-jump-at", help="Cycle at which IPOC "
                                              "jumps ahead (-1: never).")] = -1,
    timeout: Annotated[int, typer.Option("--timeout", help="Late answers after which RSI "
                                         "shuts down.")] = 100,
    stuck_axis: Annotated[int, typer.Option("--stuck-axis", help="Axis 1-6 that stops "
                                            "following (0: none).")] = 0,
    stuck_at: Annotated[int, typer.Option("--stuck-at", help="Cycle from which it is "
                                          "stuck.")] = 0,
    corr_limits: Annotated[float, typer.Option("--corr-limits", help="AXISCORRMON: ± degrees "
                                               "of AK that stop RSI.")] = 90.0,
    duration: Annotated[float, typer.Option("--duration", help="Seconds to run (0: until "
                                            "RSI shuts down).")] = 0.0,
    connect_timeout: Annotated[float, typer.Option(
        "--connect-timeout", help="Seconds to send without an answer before giving up.")]
        = 30.0,
    empty_first: Annotated[bool, typer.Option("--empty-first", help="Open with an empty "
                                              "frame, as RSI 2.3 and older.")] = False,
    precision: Annotated[int, typer.Option("--precision", help="Decimals of the values "
                                           "sent.")] = 4,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random faults.")] = 0,
    priority: Annotated[int, typer.Option("--priority", help="Run under SCHED_FIFO at this "
                                          "priority, as a controller would (0: normal).")]
        = 0,
    out: Annotated[Path | None, typer.Option("--out", help="Write what happened per cycle "
                                             "to this .npz.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """A simulated KR C4 on the robot's side of RSI, for dry runs (docs/drive.md)."""
    pose = tuple(parse_floats(start, "--start"))

    def body() -> None:
        from hgcli.console import print_json, stdout_console
        from hgcli.live.rsi.endpoint import parse_address
        from hgcli.live.rsi.sim import SimOptions, run_sim

        opts = SimOptions(target=parse_address(target), cycle_s=cycle_ms / 1e3,
                          start_deg=pose, lag_cycles=lag, jitter_s=jitter_ms / 1e3, drop=drop,
                          duplicate=duplicate, late=late, ipoc_jump_at=ipoc_jump_at,
                          timeout=timeout,
                          stuck_axis=stuck_axis, stuck_at=stuck_at,
                          corr_limits_deg=corr_limits, duration_s=duration,
                          connect_timeout_s=connect_timeout, empty_first=empty_first,
                          precision=precision, seed=seed, priority=priority)
        result = run_sim(opts)
        if out is not None:
            result.save(out)
        summary = result.summary()
        if json_out:
            print_json(summary)
            return
        stdout_console().print(f"rsi-sim: {summary['reason']}; {summary['cycles']} cycles, "
                               f"{summary['answered']} answered, {summary['late']} late",
                               highlight=False)

    guarded(body)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        sys.exit(130)
