"""The hgcli command line: one thin function per command over the library.

This is the only module that imports typer. Library errors (HgcliError) become one line on
stderr and exit code 1; usage errors exit 2; tracebacks only with --debug. Heavy libraries
are imported inside the commands, so ``hgcli --help`` stays fast.
"""

from __future__ import annotations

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
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON report for scripts.")]
ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", metavar="FILE",
                                                 help="TOML config file with stage sections.")]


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


def guarded(fn: Callable[[], R]) -> R:
    """Run a command body, turning errors into one clear line."""
    try:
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

        from hgcli.console import print_json, stdout_console
        from hgcli.robot.report import fk_table, forward_kinematics

        model = _load(robot, package_path, tip)
        q = np.asarray(values, float)
        if deg:
            q = np.where(model.is_prismatic, q, np.radians(q)) if len(q) == model.dof else q
        info = forward_kinematics(model, q)
        if json_out:
            print_json(info)
        else:
            stdout_console().print(fk_table(info))

    guarded(body)


# ---- pipeline stages (each issue replaces its stub) -----------------------------------------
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

    guarded(body)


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
        "cables": cables, "density": density, "triangles_per_m3": triangles_per_m3,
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

    guarded(body)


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
        "--min-fitness", help="Fail (exit 1) when fitness is below this (0..1; "
                              "0.5 when not given).")] = None,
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

    guarded(body)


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
        "--stream", help="Live hand input for --realtime: stdin, udp://HOST:PORT or a file "
                         "of CSV / JSON lines.")] = None,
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
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Turn the recorded hands into joint commands for the registered robot."""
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

        from hgcli.config import config_to_dict, load_section, replace_checked
        from hgcli.console import print_json, stdout_console
        from hgcli.frames import xyz_yaw_to_transform
        from hgcli.guidance import GuideConfig, guide_session
        from hgcli.session.artifacts import save_trajectory

        cfg = replace_checked(load_section(GuideConfig, config, "guide"), "guide", gain=gain,
                              control_point=control_point, engage=engage, rate_hz=rate,
                              mode=mode)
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
        if realtime:
            from hgcli.guidance.realtime import (
                RealtimeOptions,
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
            live = run_realtime(session, cfg, opts, base2world=b2w, robot=model,
                                on_ready=(lambda line: err.print(line, highlight=False))
                                if live_input else None)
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

    guarded(body)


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
    json_out: JsonOpt = False,
) -> None:
    """Replay a session and its results into rerun (.rrd or a live viewer)."""

    def body() -> None:
        from hgcli.config import load_section
        from hgcli.console import print_json, stdout_console
        from hgcli.io.config import ReplayConfig
        from hgcli.io.rerun_replay import replay_session
        from hgcli.io.tables import replay_lines

        cfg = load_section(ReplayConfig, config, "replay")
        result = replay_session(session, save=save, connect=connect, spawn=spawn, cfg=cfg)
        if json_out:
            print_json(result.to_dict())
            return
        console = stdout_console()
        for line in replay_lines(result.to_dict()):
            console.print(line, highlight=False)

    guarded(body)


SessionArg = Annotated[Path, typer.Argument(metavar="SESSION", help="Session folder.",
                                            show_default=False)]


@app.command()
def export(
    session: SessionArg,
    format_: Annotated[str, typer.Option("--format", "-f",
                                         help="mcap, rosbag2 or rosbag1.")] = "mcap",
    target: Annotated[str | None, typer.Option(
        "--target", help="Driver the commands are for: ros1-rsi (kuka_rsi_hw_interface, "
        "/position_trajectory_controller) or ros2-rsi (/joint_trajectory_controller); "
        "default by format.")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output file (rosbag2: "
                                             "folder); default SESSION/exports/.")] = None,
    start_time: Annotated[str | None, typer.Option(
        "--start-time", help="Time of the recording's start: ns since the epoch or ISO 8601 "
        "(default: the recording's own clock).")] = None,
    rate_check: Annotated[str, typer.Option(
        "--rate-check", help="Controller cycle to check against: 4ms (RSI) or 12ms.")] = "4ms",
    storage: Annotated[str, typer.Option("--storage", help="rosbag2 storage: sqlite3 or "
                                         "mcap.")] = "sqlite3",
    force: Annotated[bool, typer.Option("--force", help="Export even when the trajectory "
                                        "breaks the robot's limits.")] = False,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Export the trajectory and the scene as MCAP, ROS 2 or ROS 1 bags."""
    from hgcli.io.export import CYCLES_S, FORMATS

    if format_ not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}, got "
                                 f"{format_!r}")
    if target not in (None, "ros1-rsi", "ros2-rsi"):
        raise typer.BadParameter(f"--target must be ros1-rsi or ros2-rsi, got {target!r}")
    if rate_check not in CYCLES_S:
        raise typer.BadParameter(f"--rate-check must be 4ms or 12ms, got {rate_check!r}")
    if storage not in ("sqlite3", "mcap"):
        raise typer.BadParameter(f"--storage must be sqlite3 or mcap, got {storage!r}")

    def body() -> None:
        from hgcli.config import load_section
        from hgcli.console import print_json, stdout_console
        from hgcli.io.config import ExportConfig
        from hgcli.io.export import export_session, parse_start_time
        from hgcli.io.tables import export_tables

        cfg = load_section(ExportConfig, config, "export")
        start = parse_start_time(start_time) if start_time is not None else 0
        options: dict[str, Any] = {"target": target, "storage": storage}
        report = export_session(session, [format_], out=out,
                                start_ns=start, cycle_s=CYCLES_S[rate_check], force=force,
                                cfg=cfg, **options)
        if json_out:
            print_json(report.to_dict())
            return
        console = stdout_console()
        for table in export_tables(report.to_dict()):
            console.print(table)

    guarded(body)


def _run_and_report(items: list[str], options: Any, jobs: int, scheduler: str | None,
                    json_out: bool) -> dict[str, Any]:
    from hgcli.batch import STAGES, run_batch
    from hgcli.console import print_json, stdout_console
    from hgcli.io.tables import StageProgress, run_errors, run_table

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
    base_pose: Annotated[str | None, typer.Option(
        "--base-pose", help="Guide from this robot base in world, x,y,z,yaw (m, m, m, "
                            "degrees), instead of the registration's.")] = None,
    config: ConfigOpt = None,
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
        options = RunOptions(str(config) if config else None, cfg, str(out) if out else None,
                             workers=(os.cpu_count() or 1) if alone else 1)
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


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        sys.exit(130)
