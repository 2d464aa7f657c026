"""Write a simulated session: scan, plan, record the hands chunk by chunk, ground truth.

Hands are generated ``CHUNK`` frames at a time and appended to ``.npy`` files in a scratch
folder beside the output, then moved into the session by ``save_session(prewritten=...)``:
memory stays flat however long the recording.
Every random draw comes from a stream seeded by ``seed_rng`` (and the chunk index), so the
same configuration gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import io
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli import __version__
from hgcli.config import config_to_dict
from hgcli.errors import SimulationError
from hgcli.robot import load_robot
from hgcli.session.artifacts import Contact, Dropout, GroundTruth, ground_truth_files
from hgcli.session.ingest_config import IngestConfig
from hgcli.session.model import (
    LEFT,
    N_HAND_JOINTS,
    RIGHT,
    HandTrack,
    HeadTrack,
    Manifest,
    Session,
)
from hgcli.session.store import dumps_toml, save_session
from hgcli.sim.config import SimulateConfig
from hgcli.sim.hands import (
    Drift,
    control_point,
    frame_times_ns,
    head_chunk,
    make_faults,
    record_chunk,
)
from hgcli.sim.motion import info as plan_info
from hgcli.sim.motion import plan_motion
from hgcli.sim.scan import make_scan, rng_for
from hgcli.sim.scenarios import load_script

CHUNK = 4096  # frames per generation step (fixed: the bytes depend on it)
CONFIG_FILE = "simulate.toml"
GRASP_FILE = "ground_truth/control_truth.npy"


def command_line(cfg: SimulateConfig, out: Path | str) -> str:
    """The ``hgcli simulate`` command that makes this session (non-default options only)."""
    default = SimulateConfig()
    parts = ["hgcli", "simulate", str(out)]
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if value == getattr(default, f.name):
            continue
        opt = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(opt if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, tuple):
            parts += [opt, ",".join(f"{v:g}" for v in value)]
        elif isinstance(value, float):
            parts += [opt, f"{value:g}"]
        else:
            parts += [opt, str(value)]
    return " ".join(parts)


class _NpyWriter:
    """A ``.npy`` file written front to back in chunks (plain writes, no memory map, so
    a long recording never stays resident)."""

    def __init__(self, path: Path, dtype: Any, shape: tuple[int, ...]) -> None:
        self.path = path
        self.dtype = np.dtype(dtype)
        self.rows = shape[0]
        self.written = 0
        self.fh = path.open("wb")
        np.lib.format.write_array_header_1_0(self.fh, {
            "descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False,
            "shape": shape})

    def append(self, block: NDArray[Any]) -> None:
        self.fh.write(np.ascontiguousarray(block, dtype=self.dtype).tobytes())
        self.written += len(block)

    def close(self) -> None:
        self.fh.close()
        if self.written != self.rows:
            raise RuntimeError(f"{self.path}: wrote {self.written} of {self.rows} rows")


def _npy_bytes(arr: NDArray[Any]) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def simulate(cfg: SimulateConfig, out: Path | str, *, overwrite: bool = False,
             created_by: str | None = None) -> Path:
    """Write the simulated session ``cfg`` describes to ``out`` and return its path.

    ``created_by`` goes into the manifest (default: the equivalent ``hgcli simulate``
    command). Raises SimulationError for a scenario the robot cannot do, HgcliError when
    ``out`` exists and not ``overwrite``.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        from hgcli.errors import HgcliError

        raise HgcliError(f"{out} already exists", hint="choose another OUT or pass --force")
    robot = load_robot(cfg.robot)
    script = load_script(cfg, robot)
    frames = script.duration_s * cfg.hand_rate_hz
    if frames > IngestConfig.max_frames:  # what ingest would accept, checked before any array
        raise SimulationError(f"a {script.duration_s:,.6g} s recording at "
                              f"{cfg.hand_rate_hz:g} Hz holds {frames:,.0f} hand frames, more "
                              f"than the {IngestConfig.max_frames:,} a session may hold",
                              hint="give a shorter duration_s (--duration-s)")
    scan = make_scan(cfg, robot=robot)
    ctrl = np.stack([control_point(cfg.control_point, cfg.pinch, h) for h in (LEFT, RIGHT)])
    plan = plan_motion(cfg, robot, scan.cell, script, scan.joints, ctrl)
    faults = make_faults(cfg, plan, rng_for(cfg, 4))
    drift = Drift.make(cfg, rng_for(cfg, 5))
    t_ns = frame_times_ns(script.duration_s, cfg.hand_rate_hz, cfg.time_jitter_ms,
                          rng_for(cfg, 8))
    n = len(t_ns)

    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}.sim-", dir=out.parent))
    try:
        files = {
            "hands/t_ns.npy": ((n,), np.int64),
            "hands/position.npy": ((n, 2, N_HAND_JOINTS, 3), np.float32),
            "hands/orientation.npy": ((n, 2, N_HAND_JOINTS, 4), np.float32),
            "hands/radius.npy": ((n, 2, N_HAND_JOINTS), np.float32),
            "hands/flags.npy": ((n, 2, N_HAND_JOINTS), np.uint8),
        }
        paths = {rel: scratch / rel.replace("/", "_") for rel in files}
        writers = {rel: _NpyWriter(paths[rel], dt, shape) for rel, (shape, dt) in files.items()}
        writers["hands/t_ns.npy"].append(t_ns)
        head_pos = np.empty((n, 3), np.float32)
        head_ori = np.empty((n, 4), np.float32)
        control = np.empty((n, 2, 3), np.float32)
        for c, start in enumerate(range(0, n, CHUNK)):
            sl = slice(start, min(n, start + CHUNK))
            chunk = record_chunk(cfg, plan, faults, drift, t_ns[sl], rng_for(cfg, 6, c))
            writers["hands/position.npy"].append(chunk.position)
            writers["hands/orientation.npy"].append(chunk.orientation)
            writers["hands/radius.npy"].append(chunk.radius)
            writers["hands/flags.npy"].append(chunk.flags)
            control[sl] = chunk.control_truth
            head_pos[sl], head_ori[sl] = head_chunk(cfg, plan, t_ns[sl])
        for w in writers.values():
            w.close()
        hands = HandTrack(**{k.split("/")[1][:-4]: np.load(paths[k], mmap_mode="r")
                             for k in files})
        head = HeadTrack(t_ns=t_ns.copy(), position=head_pos, orientation=head_ori)
        joints = np.concatenate([plan.joints_at(t_ns[s:s + CHUNK] / 1e9)
                                 for s in range(0, n, CHUNK)])
        gt = _ground_truth(cfg, scan, plan, faults, t_ns, joints, control, drift)
        manifest = Manifest(
            name=out.name, robot=cfg.robot, joint_names=robot.joint_names,
            joints_at_seed=tuple(float(v) for v in scan.joints),
            seed_base2world=scan.seed_base2world, hand_rate_hz=cfg.hand_rate_hz,
            head_rate_hz=cfg.hand_rate_hz,
            created_by=created_by if created_by is not None else command_line(cfg, out),
            hgcli_version=__version__,
            warnings=("simulated session: see ground_truth.toml",),
        )
        extra = ground_truth_files(gt)
        extra[GRASP_FILE] = _npy_bytes(control)
        extra[CONFIG_FILE] = dumps_toml({"simulate": config_to_dict(cfg)}).encode()
        session = Session(manifest=manifest, mesh=scan.mesh, hands=hands, head=head)
        save_session(session, out, overwrite=overwrite, extra_files=extra,
                     prewritten={rel: paths[rel] for rel in files})
        del hands, session
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out


def _rest_point(plan: Any, pg: Any) -> tuple[float, ...]:
    """The true grasped point (world) when the hand of ``pg`` lets go."""
    g = pg.gesture
    q = plan.joints_at(np.array([g.release_s]))
    l2w = plan.base2world @ plan.robot.link_pose(q, g.link)[0]
    point = l2w[:3, :3] @ pg.control_link + l2w[:3, 3]
    return tuple(float(x) for x in point)


def _ground_truth(cfg: SimulateConfig, scan: Any, plan: Any, faults: Any,
                  t_ns: NDArray[np.int64], joints: NDArray[np.float64],
                  control: NDArray[np.float32], drift: Drift) -> GroundTruth:
    contacts = tuple(Contact(hand=pg.gesture.hand, link=pg.gesture.link,
                             start_ns=round(pg.gesture.contact_s * 1e9),
                             end_ns=round(pg.gesture.release_s * 1e9), kind=pg.gesture.kind,
                             rest_point=_rest_point(plan, pg))
                     for pg in plan.gestures)
    dropouts = tuple(Dropout(hand=h, start_ns=round(a * 1e9), end_ns=round(b * 1e9))
                     for h in (LEFT, RIGHT) for a, b in faults.dropouts[h])
    movers = [pg for pg in plan.gestures if pg.gesture.kind in ("push", "drag")]
    target_hand = movers[0].gesture.hand if movers else -1
    target_link = movers[0].gesture.link if movers else ""
    target_t = target_path = target_drift = None
    if target_hand >= 0:
        sel = np.all(np.isfinite(control[:, target_hand]), axis=1)
        target_t = t_ns[sel]
        target_path = control[sel, target_hand].astype(np.float64)
        target_drift = drift.at(target_hand, target_t / 1e9)
    stats = {k: v for k, v in scan.stats.items() if not k.startswith("time_")}
    params: dict[str, Any] = {
        "scenario": plan.script.name,
        "duration_s": plan.script.duration_s,
        "hands": plan.script.hands,
        "seed_base2world": scan.seed_base2world,
        "joints_at_seed": scan.joints,
        "voxel_m": scan.voxel_m,
        "triangles_per_m3": scan.triangles_per_m3,
        "samples": scan.samples,
        "scan": stats,
        "scan_viewpoints": scan.viewpoints,
        "latency_ms": cfg.latency_ms,
        "control_point": cfg.control_point,
        "control_truth_file": GRASP_FILE,
        "robot_extras": [n for n, on in (("tool", cfg.tool), ("cables", cfg.cables)) if on],
        "dark_links": list(scan.cell.dark_links),
        "glitches": [{"hand": h, "t_ns": round(tg * 1e9), "offset_m": off}
                     for h in (LEFT, RIGHT) for tg, off in faults.glitches[h]],
        "cell": dict(scan.cell.info),
        **plan_info(plan),
    }
    return GroundTruth(
        robot_base2world=scan.robot_base2world, contacts=contacts, dropouts=dropouts,
        joint_t_ns=t_ns.copy(), joint_positions=joints, target_t_ns=target_t,
        target_path=target_path, target_drift=target_drift, target_hand=target_hand,
        target_link=target_link,
        parameters=params,
    )
