"""The seed pose: where the user placed the seed hologram at the robot base (seed_base2world)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from hgcli.arrays import F64
from hgcli.errors import IngestError
from hgcli.frames import axes_to_rep103, pose_to_transform, xyz_yaw_to_transform
from hgcli.session.ingest_config import IngestConfig


def seed_pose(cfg: IngestConfig) -> F64:
    """seed_base2world from ``cfg.seed`` (x, y, z m, yaw deg) or ``cfg.seed_file``."""
    if cfg.seed:
        x, y, z, yaw = cfg.seed
        return xyz_yaw_to_transform(x, y, z, math.radians(yaw))
    if cfg.seed_file:
        return read_seed_file(Path(cfg.seed_file))
    return np.eye(4)


def read_seed_file(path: Path) -> F64:
    """A seed pose file (TOML or JSON; docs/ingest.md): ``position`` (m) with ``yaw_deg``,
    ``orientation_xyzw`` or a 4x4 ``matrix``; ``frame`` names the convention it was
    logged in (rep103 by default; yup_rh or unity for a pose the headset app logged)."""
    try:
        text = path.read_text(encoding="utf-8")
        doc = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except FileNotFoundError:
        raise IngestError(f"{path}: seed file not found") from None
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise IngestError(f"{path}: seed file cannot be read: {err}") from None
    seed = doc.get("seed", doc) if isinstance(doc, dict) else None
    if not isinstance(seed, dict):
        raise IngestError(f"{path}: seed file must hold a table with position and yaw_deg, "
                          "orientation_xyzw or matrix")
    try:
        if "matrix" in seed:
            pose = np.asarray(seed["matrix"], np.float64).reshape(4, 4)
        else:
            position = np.asarray(seed["position"], np.float64).reshape(3)
            if "orientation_xyzw" in seed:
                q = np.asarray(seed["orientation_xyzw"], np.float64).reshape(4)
                pose = pose_to_transform(position, q)
            else:
                x, y, z = (float(v) for v in position)
                pose = xyz_yaw_to_transform(x, y, z, math.radians(float(seed.get("yaw_deg", 0))))
        frame = str(seed.get("frame", "rep103"))
        if frame not in ("rep103", "yup_rh", "unity"):
            raise ValueError(f"frame {frame!r} is not rep103, yup_rh or unity")
    except (KeyError, TypeError, ValueError) as err:
        raise IngestError(f"{path}: seed file is malformed ({err})") from None
    if not np.all(np.isfinite(pose)):
        raise IngestError(f"{path}: seed pose is not finite")
    c = np.eye(4)
    c[:3, :3] = axes_to_rep103(frame)  # type: ignore[arg-type]
    # Both the world and the hologram's own axes follow the logged convention.
    out: F64 = c @ pose @ np.linalg.inv(c)
    r = out[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
        raise IngestError(f"{path}: seed orientation is not a rotation")
    return out
