"""What stages write into a session directory, and read back: the contracts between stages.

- ``ground_truth.toml`` (+ ``ground_truth/*.npy``): written by ``simulate``.
- ``registration.toml`` + ``cleaned_cloud.npy``: written by ``register`` (the cloud it
  matched, so replay and export need not clean the scan again; its SHA-256 in the TOML).
- ``trajectory.toml`` + ``trajectory-<hash>.npz``: written by ``guide``; records the SHA-256
  of the registration it was computed from, so a later ``register`` makes it stale.
Layouts are documented in docs/session-format.md.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64, I64
from hgcli.atomic import write_bytes
from hgcli.containment import inside
from hgcli.errors import SessionError
from hgcli.frames import check_transform
from hgcli.session.store import dumps_toml, read_toml
from hgcli.session.verify import sha256_file, verify_files

GROUND_TRUTH = "ground_truth.toml"
REGISTRATION = "registration.toml"
CLEANED_CLOUD = "cleaned_cloud.npy"
TRAJECTORY_META = "trajectory.toml"
TRAJECTORY_DATA = "trajectory.npz"
ARTIFACT_SCHEMA = 1


# ---- ground truth ---------------------------------------------------------------------
@dataclass(frozen=True)
class Contact:
    """A hand in a link's zone from ``start_ns`` to ``end_ns`` (the simulator's script)."""

    hand: int
    link: str
    start_ns: int
    end_ns: int
    kind: str = "push"
    # where the grasped point truly is when the hand lets go (world, m): the robot must
    # come to rest within the release travel of it (docs/guide.md); () when not known
    rest_point: tuple[float, ...] = ()


@dataclass(frozen=True)
class Dropout:
    """A hand not tracked from ``start_ns`` to ``end_ns``."""

    hand: int
    start_ns: int
    end_ns: int


@dataclass(frozen=True)
class GroundTruth:
    """What a simulated session really contains.

    ``joint_t_ns`` (K,) and ``joint_positions`` (K, n): the true joint trajectory where
    scripted; ``target_t_ns`` (P,) and ``target_path`` (P, 3): the world path the grasped
    point should follow; ``target_drift`` (P, 3): the headset's slow tracking error of the
    target hand at those times (the part of the tracking noise no filter can tell from
    motion; None when not known). ``parameters`` holds the simulator settings that made
    the session.
    """

    robot_base2world: F64
    contacts: tuple[Contact, ...] = ()
    dropouts: tuple[Dropout, ...] = ()
    joint_t_ns: I64 | None = None
    joint_positions: F64 | None = None
    target_t_ns: I64 | None = None
    target_path: F64 | None = None
    target_drift: F64 | None = None
    target_hand: int = -1
    target_link: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)


def ground_truth_files(gt: GroundTruth) -> dict[str, bytes]:
    """The files of a ground truth, by relative path (for save_session's ``extra_files``)."""
    arrays = {
        "joint_t_ns": gt.joint_t_ns, "joint_positions": gt.joint_positions,
        "target_t_ns": gt.target_t_ns, "target_path": gt.target_path,
        "target_drift": gt.target_drift,
    }
    out: dict[str, bytes] = {}
    listed: dict[str, str] = {}
    for key, arr in arrays.items():
        if arr is None:
            continue
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
        rel = f"ground_truth/{key}.npy"
        out[rel] = buf.getvalue()
        listed[key] = rel
    doc = {
        "schema_version": ARTIFACT_SCHEMA,
        "robot_base2world": gt.robot_base2world,
        "target_hand": gt.target_hand,
        "target_link": gt.target_link,
        "arrays": listed,
        "contacts": [vars(c) for c in gt.contacts],
        "dropouts": [vars(d) for d in gt.dropouts],
        "parameters": gt.parameters,
    }
    out[GROUND_TRUTH] = dumps_toml(doc).encode()
    return out


def load_ground_truth(session_dir: Path | str) -> GroundTruth | None:
    """The session's ground truth, or None when it has none (a real recording)."""
    d = Path(session_dir)
    path = d / GROUND_TRUTH
    if not path.exists():
        return None
    doc = read_toml(path, "the ground truth")
    try:
        arrays = {k: np.load(inside(d, str(rel), f"{path} [arrays] {k}", error=SessionError),
                             allow_pickle=False) for k, rel in doc["arrays"].items()}
        return GroundTruth(
            robot_base2world=check_transform(doc["robot_base2world"], "robot_base2world"),
            contacts=tuple(Contact(**{**c, "rest_point": tuple(c.get("rest_point", ()))})
                           for c in doc.get("contacts", [])),
            dropouts=tuple(Dropout(**x) for x in doc.get("dropouts", [])),
            target_hand=int(doc.get("target_hand", -1)),
            target_link=str(doc.get("target_link", "")),
            parameters=dict(doc.get("parameters", {})),
            **arrays,
        )
    except (KeyError, TypeError, ValueError, OSError) as err:
        raise SessionError(f"{path}: malformed ground truth ({err})") from None


# ---- registration ---------------------------------------------------------------------
@dataclass(frozen=True)
class Registration:
    """Where the robot stands in the world, how it was found and how good it is.

    ``metrics`` holds numbers (``rms_m``, ``fitness``, ``inlier_rmse_m``, ...), ``verdict``
    the quality judgement (``ok``, ``confidence``, ``reasons``), ``timing_s`` seconds per
    step, ``config`` the effective register configuration. ``cleaned_cloud`` (P, 3): the
    cropped, cleaned scene points (world, m) the pose was matched to, when just computed
    (saved beside the TOML; read back with :func:`load_cleaned_cloud`).
    """

    robot_base2world: F64
    method: str
    success: bool
    metrics: dict[str, float] = field(default_factory=dict)
    verdict: dict[str, Any] = field(default_factory=dict)
    ground_truth_error: dict[str, float] | None = None
    timing_s: dict[str, float] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    cleaned_cloud: F64 | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": ARTIFACT_SCHEMA,
            "method": self.method,
            "success": self.success,
            "robot_base2world": self.robot_base2world,
            "metrics": self.metrics,
            "verdict": self.verdict,
            "ground_truth_error": self.ground_truth_error,
            "timing_s": self.timing_s,
            "config": self.config,
        }


def save_registration(session_dir: Path | str, reg: Registration) -> Path:
    """Write the cleaned cloud (when the registration has one), then registration.toml
    naming its SHA-256; a cloud left from an earlier registration is removed."""
    import hashlib

    d = Path(session_dir)
    doc = reg.to_dict()
    cloud = d / CLEANED_CLOUD
    if reg.cleaned_cloud is not None:
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(reg.cleaned_cloud, np.float64), allow_pickle=False)
        write_bytes(cloud, buf.getvalue())
        doc["cleaned_cloud"] = {"path": CLEANED_CLOUD,
                                "sha256": hashlib.sha256(buf.getvalue()).hexdigest()}
    path = d / REGISTRATION
    write_bytes(path, dumps_toml(doc).encode())
    if reg.cleaned_cloud is None:
        cloud.unlink(missing_ok=True)
    return path


def load_cleaned_cloud(session_dir: Path | str) -> F64 | None:
    """The cleaned scene cloud (P, 3) the registration kept, checked against the SHA-256
    registration.toml records; None when the registration kept none (older sessions)."""
    d = Path(session_dir)
    path = d / REGISTRATION
    if not path.exists():
        return None
    entry = read_toml(path, "the registration").get("cleaned_cloud")
    if not isinstance(entry, dict) or "path" not in entry:
        return None
    rel = str(entry["path"])
    verify_files(d, {rel: str(entry.get("sha256"))}, what=REGISTRATION,
                 hint="run 'hgcli register' again")
    try:
        cloud = np.load(d / rel, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise SessionError(f"{d / rel}: not a readable .npy array ({err})") from None
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise SessionError(f"{d / rel}: shape {cloud.shape}, expected (P, 3)")
    return np.asarray(cloud, np.float64)


def load_registration(session_dir: Path | str) -> Registration:
    path = Path(session_dir) / REGISTRATION
    if not path.exists():
        raise SessionError(f"{Path(session_dir)}: the session has no registration",
                           hint="run 'hgcli register' first, or pass --base-pose")
    doc = read_toml(path, "the registration")
    try:
        return Registration(
            robot_base2world=check_transform(doc["robot_base2world"], "robot_base2world"),
            method=str(doc["method"]),
            success=bool(doc["success"]),
            metrics={k: float(v) for k, v in doc.get("metrics", {}).items()},
            verdict=dict(doc.get("verdict", {})),
            ground_truth_error=doc.get("ground_truth_error"),
            timing_s={k: float(v) for k, v in doc.get("timing_s", {}).items()},
            config=dict(doc.get("config", {})),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise SessionError(f"{path}: malformed registration ({err})") from None


def registration_sha256(session_dir: Path | str) -> str | None:
    path = Path(session_dir) / REGISTRATION
    return sha256_file(path) if path.exists() else None


# ---- trajectory -----------------------------------------------------------------------
@dataclass(frozen=True)
class Event:
    """Something that happened during guidance: engage, release, limit, speed_limited,
    tracking_lost, glitch, watchdog_stop, collision_slowdown, collision_stop, ..."""

    t_ns: int
    kind: str
    hand: int = -1
    link: str = ""
    detail: str = ""


@dataclass(frozen=True)
class Trajectory:
    """Joint commands at the controller rate, and what produced them.

    t_ns (M,) int64 on the controller clock (same origin as the recording); position,
    velocity, acceleration (M, n) in rad (m), per s, per s²; gain (M,) the hand-motion gain
    in force. Per hand frame: frame_t_ns (F,), frame_target (F, n) the raw joint targets
    from the decomposition, frame_link (F, 2) the engaged link index per hand (into
    ``link_names``, -1 none).
    """

    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    rate_hz: float
    t_ns: I64
    position: F64
    velocity: F64
    acceleration: F64
    gain: F64
    frame_t_ns: I64
    frame_target: F64
    frame_link: NDArray[np.int16]
    events: tuple[Event, ...] = ()
    summary: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    robot_base2world: F64 = field(default_factory=lambda: np.eye(4))
    registration_sha256: str = ""


_TRAJ_ARRAYS = ("t_ns", "position", "velocity", "acceleration", "gain",
                "frame_t_ns", "frame_target", "frame_link")


def save_trajectory(session_dir: Path | str, traj: Trajectory) -> Path:
    """Write the arrays, then trajectory.toml naming them; the toml's rename commits.

    The arrays go to a file named by their SHA-256 (``trajectory-<12 hex>.npz``), beside
    the previous trajectory's, which stays whole and current until the one rename of
    ``trajectory.toml``; then arrays no toml names any more are deleted. A kill at any
    point leaves the old trajectory or the new one loadable, never a mix."""
    d = Path(session_dir)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        arrays = {k: getattr(traj, k) for k in _TRAJ_ARRAYS}
        arrays["event_t_ns"] = np.array([e.t_ns for e in traj.events], np.int64)
        arrays["event_hand"] = np.array([e.hand for e in traj.events], np.int8)
        for key, arr in arrays.items():
            member = io.BytesIO()
            np.save(member, np.ascontiguousarray(arr), allow_pickle=False)
            zf.writestr(f"{key}.npy", member.getvalue())
    data = buf.getvalue()
    import hashlib

    digest = hashlib.sha256(data).hexdigest()
    data_name = f"trajectory-{digest[:12]}.npz"
    write_bytes(d / data_name, data)
    meta = {
        "schema_version": ARTIFACT_SCHEMA,
        "data": {"path": data_name, "sha256": digest},
        "joint_names": list(traj.joint_names),
        "link_names": list(traj.link_names),
        "rate_hz": traj.rate_hz,
        "robot_base2world": traj.robot_base2world,
        "registration_sha256": traj.registration_sha256,
        "summary": traj.summary,
        "config": traj.config,
        "events": [{"t_ns": e.t_ns, "kind": e.kind, "hand": e.hand, "link": e.link,
                    "detail": e.detail} for e in traj.events],
    }
    path = d / TRAJECTORY_META
    write_bytes(path, dumps_toml(meta).encode())
    for old in [d / TRAJECTORY_DATA, *d.glob("trajectory-*.npz")]:
        if old.name != data_name and old.is_file() and not old.is_symlink():
            old.unlink(missing_ok=True)
    return path


def load_trajectory(session_dir: Path | str, *, check_fresh: bool = True) -> Trajectory:
    """Read the trajectory; with ``check_fresh`` refuse one older than the registration."""
    d = Path(session_dir)
    path = d / TRAJECTORY_META
    if not path.exists():
        raise SessionError(f"{d}: the session has no trajectory", hint="run 'hgcli guide' first")
    meta = read_toml(path, "the trajectory")
    data_path = inside(d, str(meta.get("data", {}).get("path", TRAJECTORY_DATA)),
                       f"{path} [data] path", error=SessionError)
    if not data_path.is_file():
        raise SessionError(f"{data_path}: file is missing")
    verify_files(d, {str(meta.get("data", {}).get("path", TRAJECTORY_DATA)):
                     str(meta.get("data", {}).get("sha256"))},
                 what=path.name, hint="run 'hgcli guide' again")
    if check_fresh:
        current = registration_sha256(d)
        recorded = str(meta.get("registration_sha256", ""))
        if recorded and current != recorded:
            raise SessionError(f"{path}: the trajectory is stale (the registration changed "
                               "after it was computed)", hint="run 'hgcli guide' again")
    try:
        with np.load(data_path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        events = tuple(Event(int(e["t_ns"]), str(e["kind"]), int(e.get("hand", -1)),
                             str(e.get("link", "")), str(e.get("detail", "")))
                       for e in meta.get("events", []))
        return Trajectory(
            joint_names=tuple(meta["joint_names"]),
            link_names=tuple(meta["link_names"]),
            rate_hz=float(meta["rate_hz"]),
            events=events,
            summary=dict(meta.get("summary", {})),
            config=dict(meta.get("config", {})),
            robot_base2world=check_transform(meta["robot_base2world"], "robot_base2world"),
            registration_sha256=str(meta.get("registration_sha256", "")),
            **{k: arrays[k] for k in _TRAJ_ARRAYS},
        )
    except (KeyError, TypeError, ValueError, OSError, zipfile.BadZipFile) as err:
        raise SessionError(f"{path}: malformed trajectory ({err})") from None
