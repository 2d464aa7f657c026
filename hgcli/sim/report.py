"""What ``hgcli simulate`` prints: a summary of the written session (dict and rich table)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hgcli.session.artifacts import load_ground_truth
from hgcli.session.store import load_manifest


def summary(path: Path, seconds: float) -> dict[str, Any]:
    """Stable-keyed facts about a simulated session (JSON-ready)."""
    manifest = load_manifest(path)
    gt = load_ground_truth(path)
    assert gt is not None
    p = gt.parameters
    scan = p.get("scan", {})
    seed = np.asarray(p["seed_base2world"], float)
    err_t = float(np.linalg.norm(seed[:3, 3] - gt.robot_base2world[:3, 3]))
    cos = (np.trace(seed[:3, :3].T @ gt.robot_base2world[:3, :3]) - 1.0) / 2.0
    return {
        "session": str(path),
        "scenario": p.get("scenario"),
        "robot": manifest.robot,
        "duration_s": p.get("duration_s"),
        "hand_rate_hz": manifest.hand_rate_hz,
        "frames": len(gt.joint_t_ns) if gt.joint_t_ns is not None else 0,
        "hands": p.get("hands"),
        "triangles": scan.get("triangles"),
        "robot_triangles": scan.get("robot_triangles"),
        "voxel_m": p.get("voxel_m"),
        "triangles_per_m2": scan.get("triangles_per_m2"),
        "contacts": len(gt.contacts),
        "dropouts": len(gt.dropouts),
        "glitches": len(p.get("glitches", [])),
        "seed_error_m": err_t,
        "seed_error_deg": float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))),
        "seconds": seconds,
    }


def summary_table(info: dict[str, Any]) -> Any:
    """A rich table of :func:`summary`."""
    from rich.table import Table

    table = Table(title=f"simulated session {info['session']}", show_header=False)
    table.add_column("what")
    table.add_column("value", justify="right")
    fmt = {"voxel_m": "{:.4f}", "triangles_per_m2": "{:.0f}", "seed_error_m": "{:.3f}",
           "seed_error_deg": "{:.1f}", "seconds": "{:.2f}", "duration_s": "{:.1f}"}
    for key, value in info.items():
        if key == "session":
            continue
        text = fmt.get(key, "{}").format(value) if value is not None else "-"
        table.add_row(key.replace("_", " "), text)
    return table
