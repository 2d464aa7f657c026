"""Ingest: headset recordings into one canonical session directory.

The steps, in order: detect each file's format (or take the one given), read it with its
importer, normalise (units to metres, frame to REP-103, mirrored winding fixed, clocks to
int64 ns from the first sample), validate (finite, within ``max_coordinate_m``, time
increasing, duplicates within tolerance), merge the files into one session, attach seed,
robot and joint state, and save it atomically (nothing is left behind on any error).
Importers live in ``formats/``, the per-track normalisation in ``normalise.py``, the seed
pose in ``seed.py``; this module composes them and checks what spans files (clocks,
duplicates, dropouts, one source per kind).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli import __version__
from hgcli.arrays import I64
from hgcli.config import config_to_dict
from hgcli.errors import IngestError
from hgcli.frames import SourceFrame, matrix_to_quat_xyzw
from hgcli.session.formats import detect, get_importer
from hgcli.session.formats.base import (
    EmbeddedSession,
    Importer,
    Locator,
    RawHands,
    RawHead,
    RawMesh,
    ReadOptions,
    too_many,
)
from hgcli.session.ingest_config import METRES_PER_UNIT, IngestConfig
from hgcli.session.model import (
    HANDS,
    MAX_ABS_T_NS,
    HandTrack,
    HeadTrack,
    Manifest,
    Session,
    SourceFile,
    SpatialMesh,
    longest_gap,
)
from hgcli.session.normalise import normalise_hands, normalise_head, normalise_mesh
from hgcli.session.seed import read_seed_file, seed_pose
from hgcli.session.store import dumps_toml, save_session
from hgcli.session.verify import sha256_file

CONFIG_FILE = "ingest.toml"
FRAME_NAMES: tuple[SourceFrame, ...] = ("rep103", "yup_rh", "unity")


@dataclass(frozen=True)
class InputFile:
    """A recording to ingest, optionally with its format (an importer name), length unit
    (m, cm, mm), up axis (y, z) or frame convention (rep103, yup_rh, unity) given for this
    file alone; None takes the configuration's value, then the file's own."""

    path: Path
    format: str | None = None
    units: str | None = None
    up_axis: str | None = None
    source_frame: str | None = None


@dataclass(frozen=True)
class IngestResult:
    """The written session: its folder, manifest and a JSON-ready summary (docs/ingest.md)."""

    session_dir: Path
    manifest: Manifest
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class _Read:
    """One file after reading and normalisation, in world metres, on its own clock."""

    source: SourceFile
    importer: Importer
    frame: SourceFrame
    units_m: float
    mesh: RawMesh | None
    hands: RawHands | None
    head: RawHead | None
    details: dict[str, object]
    embedded: EmbeddedSession | None = None


# ---- the pipeline ---------------------------------------------------------------------
def ingest(inputs: Sequence[InputFile | Path | str], cfg: IngestConfig, out: Path | str, *,
           overwrite: bool = False, created_by: str = "hgcli ingest") -> IngestResult:
    """Read, normalise, validate and merge recordings, and write the session to ``out``."""
    files = [i if isinstance(i, InputFile) else InputFile(Path(i)) for i in inputs]
    if not files:
        raise IngestError("no input files given", hint="pass a spatial mesh and a hand recording")
    out_dir = Path(out)
    if out_dir.exists() and not overwrite:
        raise IngestError(f"{out_dir} already exists", hint="choose another --out or pass --force")
    warnings: list[str] = []
    robot_warnings: list[str] = []
    # The cheap checks of what the user typed first, then the recordings.
    for f in files:
        _check_size(f.path, cfg)
    seed = seed_pose(cfg)
    robot_spec, joint_names, joints = _robot(cfg, robot_warnings)
    reads = [_read_one(f, cfg, warnings) for f in files]
    mesh, mesh_info = _merge_meshes(reads, cfg)
    hands, head, track_info = _tracks(reads, cfg, warnings)
    hand_rate, head_rate = _rate(hands.t_ns), _rate(head.t_ns)
    clock_origin = _clock_origin(reads)
    name = cfg.name or out_dir.name
    extra_files: dict[str, bytes] = {}
    embedded = _embedded(reads)
    if embedded is not None:
        # A session carried whole (an hgcli MCAP): its own seed, robot state, rates and
        # warnings stand unless the user gave them anew.
        m = embedded.manifest
        if not cfg.seed and not cfg.seed_file:
            seed = m.seed_base2world
        if cfg.robot == IngestConfig.robot and not cfg.joints_at_seed:
            robot_spec, joint_names, joints = m.robot, m.joint_names, m.joints_at_seed
            robot_warnings = []
        if len(reads) == 1:
            hand_rate, head_rate = m.hand_rate_hz, m.head_rate_hz
        name = cfg.name or m.name
        clock_origin = m.clock_origin_ns if clock_origin is None else clock_origin
        warnings = [*m.warnings, *warnings]
        extra_files = dict(embedded.extra_files)
    elif not cfg.seed and not cfg.seed_file:
        warnings.append("no seed pose given (--seed or --seed-file): the seed is the world "
                        "origin, which registration uses as its first guess")
    warnings = [*robot_warnings, *warnings]
    manifest = Manifest(
        name=name,
        robot=robot_spec,
        joint_names=joint_names,
        joints_at_seed=joints,
        seed_base2world=seed,
        hand_rate_hz=hand_rate,
        head_rate_hz=head_rate,
        created_by=created_by,
        hgcli_version=__version__,
        sources=tuple(r.source for r in reads),
        warnings=tuple(warnings),
        clock_origin_ns=clock_origin,
    )
    session = Session(manifest=manifest, mesh=mesh, hands=hands, head=head)
    config_doc = dumps_toml({"ingest": config_to_dict(cfg)}).encode()
    save_session(session, out_dir, overwrite=overwrite,
                 extra_files={**extra_files, CONFIG_FILE: config_doc})
    summary = _summary(out_dir, reads, manifest, mesh_info, track_info, hands, head)
    return IngestResult(session_dir=out_dir, manifest=manifest, summary=summary)


def _embedded(reads: list[_Read]) -> EmbeddedSession | None:
    """The one session carried whole among the inputs, if any."""
    having = [r for r in reads if r.embedded is not None]
    if len(having) > 1:
        names = ", ".join(r.source.path for r in having)
        raise IngestError(f"more than one input carries a whole hgcli session: {names}",
                          hint="ingest one exported MCAP at a time")
    return having[0].embedded if having else None


def _frame_named(name: str) -> SourceFrame | None:
    return next((f for f in FRAME_NAMES if f == name), None)


def _frame_for(default: SourceFrame, source_frame: str, up_axis: str) -> SourceFrame:
    """The frame a file is read in: the one named, else the up axis's, else its own."""
    named = _frame_named(source_frame)
    if named is not None:
        return named
    if up_axis == "z":
        return "rep103"
    if up_axis == "y" and default == "rep103":
        return "yup_rh"
    return default


def _choice(path: Path, what: str, value: str, allowed: tuple[str, ...]) -> str:
    if value and value not in allowed:
        raise IngestError(f"{path}: {what} {value!r} is not one of {', '.join(allowed)}")
    return value


def _check_size(path: Path, cfg: IngestConfig) -> None:
    if not path.is_file():
        raise IngestError(f"{path}: no such file" if not path.exists() else
                          f"{path}: is not a regular file")
    size = path.stat().st_size
    if size > cfg.max_file_mb * 1e6:
        raise IngestError(f"{path}: {size / 1e6:,.0f} MB, more than the limit of "
                          f"{cfg.max_file_mb:,.0f} MB for one input",
                          hint="raise [ingest] max_file_mb in a --config file if this "
                               "machine has the memory")


def _read_one(item: InputFile, cfg: IngestConfig, warnings: list[str]) -> _Read:
    path = item.path
    if not path.is_file():
        raise IngestError(f"{path}: no such file" if not path.exists() else
                          f"{path}: is not a regular file")
    units = _choice(path, "unit", item.units or cfg.units, tuple(METRES_PER_UNIT))
    up_axis = _choice(path, "up axis", item.up_axis or cfg.up_axis, ("y", "z"))
    source_frame = _choice(path, "frame", item.source_frame or cfg.source_frame, FRAME_NAMES)
    name = item.format or cfg.format
    importer = get_importer(name) if name else detect(path)
    options = ReadOptions(units_m=METRES_PER_UNIT[units] if units else None,
                          source_frame=_frame_named(source_frame),
                          max_triangles=cfg.max_triangles, max_frames=cfg.max_frames,
                          max_json_depth=cfg.max_json_depth)
    rec = importer.read(path, options)
    for what, count, bound, key in (
            ("triangles", len(rec.mesh.faces) if rec.mesh else 0, cfg.max_triangles,
             "max_triangles"),
            ("hand frames", len(rec.hands.t_ns) if rec.hands else 0, cfg.max_frames,
             "max_frames"),
            ("head frames", len(rec.head.t_ns) if rec.head else 0, cfg.max_frames,
             "max_frames")):
        if count > bound:  # formats that cannot be counted before they are read
            raise too_many(path, what, count, bound, key)
    warnings.extend(rec.warnings)
    frame = _frame_for(rec.source_frame, source_frame, up_axis)
    units_m = options.units_m if options.units_m is not None else rec.units_m
    source = SourceFile(path=str(path), sha256=sha256_file(path), format=importer.name)
    limit = cfg.max_coordinate_m
    mesh = normalise_mesh(path, rec.mesh, frame, units_m, limit) if rec.mesh else None
    hands = normalise_hands(path, rec.hands, frame, units_m, limit) if rec.hands else None
    head = normalise_head(path, rec.head, frame, units_m, limit) if rec.head else None
    if rec.embedded is not None and frame == "rep103" and units_m == 1.0:
        # A canonical session needs no conversion: keep its arrays bit for bit (the
        # normalisation above still checked them) rather than the float64 round trip.
        mesh, hands, head = rec.mesh, rec.hands, rec.head
    return _Read(source, importer, frame, units_m, mesh, hands, head, dict(rec.details),
                 rec.embedded)


def _merge_meshes(reads: list[_Read], cfg: IngestConfig) -> tuple[SpatialMesh, dict[str, Any]]:
    meshes = [r.mesh for r in reads if r.mesh is not None]
    if not meshes:
        raise IngestError("none of the inputs holds a spatial mesh",
                          hint="add the Device Portal OBJ (or a PLY/GLB/STL) of the cell")
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    verts = np.concatenate([m.vertices for m in meshes])
    faces = np.concatenate([m.faces + off for m, off in zip(meshes, offsets, strict=True)])
    mesh = SpatialMesh(vertices=verts, faces=faces)
    tri = verts[faces]
    area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())
    bounds = mesh.bounds
    info = {"vertices": len(verts), "faces": len(faces), "parts": sum(m.parts for m in meshes),
            "files": len(meshes), "bounds_min": bounds[0], "bounds_max": bounds[1],
            "size_m": bounds[1] - bounds[0], "area_m2": area}
    return mesh, info


def _clean_time(path: str, t: I64, where: Locator, what: str, cfg: IngestConfig,
                warnings: list[str]) -> NDArray[np.bool_]:
    """Which samples to keep: raise when a time is out of range, goes backwards or pauses
    longer than ``max_gap_s``; drop repeated time stamps."""
    far = np.flatnonzero(np.abs(t) >= MAX_ABS_T_NS)  # before any difference can overflow
    if len(far):
        i = int(far[0])
        raise IngestError(f"{path}: {what} time {int(t[i])} ns at {where.where(i)} is beyond "
                          f"±2^62 ns (146 years): not a recording's clock",
                          hint="the file is corrupt, or its time column is not a time")
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    if len(back):
        i = int(back[0]) + 1
        raise IngestError(f"{path}: {what} time goes backwards ({int(dt[i - 1])} ns) at "
                          f"{where.where(i)}", hint="the file is corrupt or its samples are "
                          "out of order")
    i, gap = longest_gap(t)
    if gap > cfg.max_gap_s * 1e9:
        raise IngestError(f"{path}: {what} time pauses {gap * 1e-9:,.1f} s between "
                          f"{where.where(i - 1)} and {where.where(i)}, longer than [ingest] "
                          f"max_gap_s = {cfg.max_gap_s:g} s: guiding through it would "
                          "command a standstill that long",
                          hint="split the recording at the pause, or raise max_gap_s in a "
                               "--config file")
    keep = np.ones(len(t), bool)
    dup = np.flatnonzero(dt == 0) + 1
    if len(dup):
        share = len(dup) / len(t)
        if share > cfg.max_duplicate_share:
            raise IngestError(f"{path}: {len(dup)} of {len(t)} {what} samples repeat the time "
                              f"stamp before them ({100 * share:.1f} %, first at "
                              f"{where.where(int(dup[0]))}): duplicate frames",
                              hint="raise [ingest] max_duplicate_share to accept them")
        keep[dup] = False
        warnings.append(f"{path}: dropped {len(dup)} {what} samples with a repeated time "
                        f"stamp (first at {where.where(int(dup[0]))})")
    return keep


def _one(reads: list[_Read], kind: str) -> _Read | None:
    having = [r for r in reads if getattr(r, kind) is not None]
    if len(having) > 1:
        names = ", ".join(r.source.path for r in having)
        raise IngestError(f"more than one input holds {kind}: {names}",
                          hint="give one recording per kind (mesh, hands, head)")
    return having[0] if having else None


# A recording whose first time stamp lies in these years was made on a wall clock (Unix
# epoch ns); device clocks that count from boot or from the page's load are far below.
WALL_CLOCK_NS = (946_684_800_000_000_000, 4_102_444_800_000_000_000)  # 2000-01-01, 2100-01-01


def _clock_origin(reads: list[_Read]) -> int | None:
    """The wall-clock time of the session's t = 0 (its earliest track sample), when the
    tracks' clock is a wall clock; else None."""
    firsts = [int(x.t_ns[0]) for r in reads for x in (r.hands, r.head)
              if x is not None and len(x.t_ns)]
    if not firsts:
        return None
    t0 = min(firsts)
    return t0 if WALL_CLOCK_NS[0] <= t0 < WALL_CLOCK_NS[1] else None


def _tracks(reads: list[_Read], cfg: IngestConfig,
            warnings: list[str]) -> tuple[HandTrack, HeadTrack, dict[str, Any]]:
    hands_read = _one(reads, "hands")
    head_read = _one(reads, "head")
    info: dict[str, Any] = {"duplicates_dropped": {"hands": 0, "head": 0}}
    hands_raw = hands_read.hands if hands_read else None
    head_raw = head_read.head if head_read else None
    firsts = [int(x.t_ns[0]) for x in (hands_raw, head_raw) if x is not None and len(x.t_ns)]
    t0 = min(firsts) if firsts else 0
    if hands_raw is not None and hands_read is not None:
        keep = _clean_time(hands_read.source.path, hands_raw.t_ns, hands_raw.where, "hand",
                           cfg, warnings)
        info["duplicates_dropped"]["hands"] = int(np.count_nonzero(~keep))
        hands = HandTrack(t_ns=(hands_raw.t_ns[keep] - t0).astype(np.int64),
                          position=np.ascontiguousarray(hands_raw.position[keep]),
                          orientation=np.ascontiguousarray(hands_raw.orientation[keep]),
                          radius=np.ascontiguousarray(hands_raw.radius[keep]),
                          flags=np.ascontiguousarray(hands_raw.flags[keep]))
    else:
        hands = HandTrack.empty(0)
        warnings.append("no hand recording among the inputs: the session has no hands")
    if head_raw is not None and head_read is not None:
        keep = _clean_time(head_read.source.path, head_raw.t_ns, head_raw.where, "head", cfg,
                           warnings)
        info["duplicates_dropped"]["head"] = int(np.count_nonzero(~keep))
        head = HeadTrack(t_ns=(head_raw.t_ns[keep] - t0).astype(np.int64),
                         position=head_raw.position[keep].astype(np.float32),
                         orientation=head_raw.orientation[keep].astype(np.float32))
    else:
        head = HeadTrack(np.zeros(0, np.int64), np.zeros((0, 3), np.float32),
                         np.zeros((0, 4), np.float32))
    info["dropouts"] = [_dropouts(hands, h, cfg, warnings) for h in range(2)]
    return hands, head, info


def _dropouts(hands: HandTrack, h: int, cfg: IngestConfig, warnings: list[str]) -> dict[str, Any]:
    """Share of frames a hand is untracked and its gaps (time from last to next tracked)."""
    n = len(hands)
    if n == 0:
        return {"hand": HANDS[h], "tracked_share": 0.0, "dropout_share": 1.0,
                "dropouts": 0, "longest_dropout_s": 0.0}
    tracked = hands.tracked[:, h]
    share = 1.0 - float(np.count_nonzero(tracked)) / n
    if not tracked.any():
        warnings.append(f"the {HANDS[h]} hand is never tracked")
        return {"hand": HANDS[h], "tracked_share": 0.0, "dropout_share": 1.0,
                "dropouts": 1, "longest_dropout_s": hands.duration_s}
    edges = np.diff(np.concatenate([[0], (~tracked).astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)  # exclusive
    t = hands.t_ns
    gaps = []
    for s, e in zip(starts, ends, strict=True):
        before = t[s - 1] if s > 0 else t[s]
        after = t[e] if e < n else t[e - 1]
        gaps.append((int(after - before) / 1e9, float((t[s] - t[0]) / 1e9)))
    longest = max(gaps, default=(0.0, 0.0))
    long_gaps = [g for g in gaps if g[0] > cfg.long_dropout_s]
    if long_gaps:
        warnings.append(f"the {HANDS[h]} hand has {len(long_gaps)} dropout(s) longer than "
                        f"{cfg.long_dropout_s:g} s (longest {longest[0]:.2f} s at "
                        f"{longest[1]:.2f} s)")
    return {"hand": HANDS[h], "tracked_share": 1.0 - share, "dropout_share": share,
            "dropouts": len(gaps), "longest_dropout_s": longest[0]}


def _rate(t_ns: I64) -> float:
    if len(t_ns) < 2:
        return 0.0
    return float(1e9 / np.median(np.diff(t_ns)))


# ---- seed and robot -------------------------------------------------------------------
def _robot(cfg: IngestConfig, warnings: list[str]) -> tuple[str, tuple[str, ...],
                                                            tuple[float, ...]]:
    from hgcli.robot import BUILTIN_ROBOTS, load_robot

    model = load_robot(cfg.robot, package_paths=[Path(p) for p in cfg.package_paths])
    spec = cfg.robot if cfg.robot in BUILTIN_ROBOTS else str(Path(cfg.robot).resolve())
    if not cfg.joints_at_seed:
        warnings.append(f"no joint values at seed time given (--joints): taken as all zero "
                        f"for {model.dof} joints")
        return spec, model.joint_names, (0.0,) * model.dof
    q = np.asarray(cfg.joints_at_seed, np.float64)
    if len(q) != model.dof:
        raise IngestError(f"--joints: robot {cfg.robot!r} has {model.dof} joints "
                          f"({', '.join(model.joint_names)}), got {len(q)} values")
    if cfg.joints_in_degrees:
        q = np.where(model.is_prismatic, q, np.radians(q))
    outside = ~((q >= model.lower - 1e-9) & (q <= model.upper + 1e-9))
    if outside.any():
        j = int(np.argmax(outside))
        raise IngestError(f"--joints: {model.joint_names[j]} = {q[j]:.4g} is outside its "
                          f"limits [{model.lower[j]:.4g}, {model.upper[j]:.4g}]",
                          hint="values are radians unless --deg is given")
    return spec, model.joint_names, tuple(float(v) for v in q)


# ---- summary --------------------------------------------------------------------------
def _summary(out: Path, reads: list[_Read], manifest: Manifest, mesh_info: dict[str, Any],
             track_info: dict[str, Any], hands: HandTrack, head: HeadTrack) -> dict[str, Any]:
    starts = [int(t[0]) for t in (hands.t_ns, head.t_ns) if len(t)]
    ends = [int(t[-1]) for t in (hands.t_ns, head.t_ns) if len(t)]
    duration = (max(ends) - min(starts)) / 1e9 if starts else 0.0
    seed = manifest.seed_base2world
    yaw = math.degrees(math.atan2(seed[1, 0], seed[0, 0]))
    return {
        "session": str(out),
        "sources": [{"path": r.source.path, "format": r.importer.name,
                     "sha256": r.source.sha256, "frame": r.frame, "units_m": r.units_m,
                     "provides": sorted(k for k in ("mesh", "hands", "head")
                                        if getattr(r, k) is not None),
                     "details": r.details} for r in reads],
        "duration_s": duration,
        "hands": {"frames": len(hands), "rate_hz": manifest.hand_rate_hz,
                  "duplicates_dropped": track_info["duplicates_dropped"]["hands"],
                  "per_hand": track_info["dropouts"]},
        "head": {"samples": len(head), "rate_hz": manifest.head_rate_hz,
                 "duplicates_dropped": track_info["duplicates_dropped"]["head"]},
        "mesh": mesh_info,
        "seed": {"position": seed[:3, 3], "yaw_deg": yaw,
                 "orientation_xyzw": matrix_to_quat_xyzw(seed[:3, :3])},
        "robot": {"name": manifest.robot, "joint_names": list(manifest.joint_names),
                  "joints_at_seed": list(manifest.joints_at_seed)},
        "warnings": list(manifest.warnings),
    }


__all__ = ["IngestConfig", "IngestResult", "InputFile", "ingest", "read_seed_file", "seed_pose"]
