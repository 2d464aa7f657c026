"""What a run on a robot over RSI leaves in the session: ``drive.npz`` + ``drive.toml``.

Written by ``hgcli drive`` and by ``hgcli guide --realtime --rsi`` (the same record, its
``source`` saying which), read by ``replay`` and ``export --measured``. Per RSI cycle
(one packet from the robot and the answer to it): ``ipoc`` (K,) int64, ``t_ns`` (K,) int64
arrival since the first packet, ``answer_ns`` (K,) int64 receive to send, ``delay`` (K,)
the robot's late counter, ``phase`` (K,) int8 (0 hold, 1 run, 2 brake, 3 rest), ``resent``
(K,) bool, ``measured`` (K, n) rad (AIPos; NaN when the packet had none), ``command``
(K, n) rad and ``ak_deg`` (K, n). The toml holds the report, the joint names, the npz's
SHA-256 and ``trajectory_cycle``: the cycle that sent the trajectory's first sample, which
puts the robot's cycles on the trajectory's clock (docs/drive.md, "What is recorded").
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64, I64
from hgcli.atomic import write_bytes
from hgcli.errors import SessionError
from hgcli.session.store import dumps_toml, read_toml
from hgcli.session.verify import verify_files

DRIVE_DATA = "drive.npz"
DRIVE_META = "drive.toml"
RUN_PHASE = 1
_ARRAYS = ("ipoc", "t_ns", "answer_ns", "delay", "phase", "resent", "measured", "command",
           "ak_deg")


@dataclass(frozen=True)
class DriveRecord:
    """One run on the robot, per cycle (see the module docstring for the arrays)."""

    source: str
    joint_names: tuple[str, ...]
    trajectory_cycle: int
    ipoc: I64
    t_ns: I64
    answer_ns: I64
    delay: I64
    phase: NDArray[np.int8]
    resent: NDArray[np.bool_]
    measured: F64
    command: F64
    ak_deg: F64
    report: dict[str, Any]

    def __len__(self) -> int:
        return len(self.t_ns)

    def on_trajectory_clock(self, trajectory_t0_ns: int) -> I64:
        """Each cycle's arrival (K,) int64 ns on the trajectory's clock: the cycle that
        sent the trajectory's first sample at ``trajectory_t0_ns``, the others as far from
        it as the robot's packets came (so the robot's own clock, not the trajectory's)."""
        anchor = int(self.t_ns[self.trajectory_cycle]) if len(self) else 0
        out: I64 = self.t_ns - anchor + int(trajectory_t0_ns)
        return out

    def has_measured(self) -> NDArray[np.bool_]:
        """Cycles (K,) whose packet carried AIPos."""
        ok: NDArray[np.bool_] = np.all(np.isfinite(self.measured), axis=1)
        return ok

    def following_error(self) -> F64:
        """(K, n) rad: the command answered to the packet before minus the AIPos of this
        one (the robot moves to an answer during the next cycle, so with no lag this is 0);
        NaN at the first cycle and where AIPos is missing."""
        err = np.full_like(self.measured, np.nan)
        err[1:] = self.command[:-1] - self.measured[1:]
        return err


def trajectory_cycle(phase: NDArray[Any], resent: NDArray[Any], before: int) -> int:
    """The cycle that sent the trajectory's first sample: the ``before``-th command the
    loop took from its feed (cycles running and not sending a missed command again), the
    ``before`` ones ahead of it being the approach; 0 when the feed never got that far."""
    taken = np.flatnonzero((np.asarray(phase) == RUN_PHASE) & ~np.asarray(resent, bool))
    return int(taken[before]) if len(taken) > before else 0


def save_drive_record(session_dir: Path, arrays: Mapping[str, NDArray[Any]], *,
                      source: str, joint_names: tuple[str, ...], trajectory_cycle: int,
                      report: dict[str, Any]) -> Path:
    """Write drive.npz, then drive.toml (which names the former's SHA-256); drive.toml."""
    buf = io.BytesIO()
    columns: dict[str, Any] = {k: np.asarray(arrays[k]) for k in _ARRAYS}
    np.savez_compressed(buf, **columns)
    data = buf.getvalue()
    write_bytes(session_dir / DRIVE_DATA, data)
    meta = {"data": {"path": DRIVE_DATA, "sha256": hashlib.sha256(data).hexdigest()},
            "source": source, "joint_names": list(joint_names),
            "trajectory_cycle": int(trajectory_cycle), "report": report}
    path = session_dir / DRIVE_META
    write_bytes(path, dumps_toml(meta).encode())
    return path


def load_drive_record(session_dir: Path | str) -> DriveRecord | None:
    """The session's record of its last run on a robot, or None when it has none."""
    d = Path(session_dir)
    path = d / DRIVE_META
    if not path.exists():
        return None
    meta = read_toml(path, "the drive record")
    verify_files(d, {DRIVE_DATA: str(meta.get("data", {}).get("sha256"))}, what=path.name,
                 hint="drive the session again, or delete drive.toml and drive.npz")
    try:
        with np.load(d / DRIVE_DATA, allow_pickle=False) as npz:
            a = {k: npz[k] for k in _ARRAYS}
        names = tuple(str(n) for n in meta["joint_names"])
        k, n = len(a["t_ns"]), len(names)
        for key in ("measured", "command", "ak_deg"):
            if a[key].shape != (k, n):
                raise ValueError(f"{key} has shape {a[key].shape}, not ({k}, {n})")
        cycle = int(meta.get("trajectory_cycle", 0))
        if k and not 0 <= cycle < k:
            raise ValueError(f"trajectory_cycle {cycle} is not one of the {k} cycles")
        return DriveRecord(
            source=str(meta.get("source", "drive")), joint_names=names,
            trajectory_cycle=cycle,
            ipoc=a["ipoc"].astype(np.int64), t_ns=a["t_ns"].astype(np.int64),
            answer_ns=a["answer_ns"].astype(np.int64), delay=a["delay"].astype(np.int64),
            phase=a["phase"].astype(np.int8), resent=a["resent"].astype(bool),
            measured=a["measured"].astype(np.float64),
            command=a["command"].astype(np.float64), ak_deg=a["ak_deg"].astype(np.float64),
            report=dict(meta.get("report", {})))
    except (KeyError, TypeError, ValueError, OSError, zipfile.BadZipFile) as err:
        raise SessionError(f"{path}: malformed drive record ({err})") from None
