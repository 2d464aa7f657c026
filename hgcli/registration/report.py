"""How a registration is shown: a rich table for people, a plain dict for JSON."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hgcli.frames import quat_from_matrix
from hgcli.session.artifacts import Registration


def registration_dict(reg: Registration, *, path: Path | None = None) -> dict[str, Any]:
    """The JSON report: the artifact's fields plus the pose as xyz / quaternion / yaw."""
    out = reg.to_dict()
    pose = reg.robot_base2world
    out["position_m"] = [float(v) for v in pose[:3, 3]]
    out["quaternion_xyzw"] = [float(v) for v in quat_from_matrix(pose[:3, :3])]
    out["yaw_deg"] = float(np.degrees(np.arctan2(pose[1, 0], pose[0, 0])))
    if path is not None:
        out["path"] = str(path)
    return out


def _mm(value: float) -> str:
    return "—" if not np.isfinite(value) else f"{1000 * value:.1f} mm"


def registration_table(reg: Registration, *, path: Path | None = None) -> Any:
    """A rich Table summarising pose, quality, verdict and time."""
    from rich.table import Table

    m = reg.metrics
    v = reg.verdict
    status = "[green]registered[/]" if reg.success else "[red]could not register[/]"
    table = Table(title=f"register: {status} ({reg.method})", show_header=False,
                  title_justify="left")
    table.add_column("what", style="bold")
    table.add_column("value")
    p = reg.robot_base2world[:3, 3]
    yaw = float(np.degrees(np.arctan2(reg.robot_base2world[1, 0], reg.robot_base2world[0, 0])))
    table.add_row("robot base in world", f"x {p[0]:.4f}  y {p[1]:.4f}  z {p[2]:.4f} m, "
                                         f"yaw {yaw:.2f} deg")
    table.add_row("RMS (paper's metric)", _mm(m.get("rms_m", float("nan"))))
    fit, tight = m.get("fitness", float("nan")), m.get("tight_fitness", float("nan"))
    table.add_row("fitness / tight fitness", f"{fit:.3f} / {tight:.3f}")
    table.add_row("seen by the scan: share / fitness / tight",
                  f"{m.get('coverage', float('nan')):.3f} / "
                  f"{m.get('visible_fitness', float('nan')):.3f} / "
                  f"{m.get('visible_tight_fitness', float('nan')):.3f}")
    table.add_row("inlier RMSE", _mm(m.get("inlier_rmse_m", float("nan"))))
    table.add_row("bias estimate", f"{_mm(m.get('bias_m', float('nan')))}, "
                                   f"{m.get('bias_deg', float('nan')):.2f} deg; link spread "
                                   f"{_mm(m.get('link_spread_m', float('nan')))}")
    table.add_row("ambiguity (best rival / best)", f"{m.get('ambiguity', 0.0):.2f}")
    table.add_row("confidence", f"{v.get('confidence', 0.0):.2f}")
    for reason in v.get("reasons", []):
        table.add_row("[red]problem[/]", str(reason))
    for warning in v.get("warnings", []):
        table.add_row("[yellow]warning[/]", str(warning))
    if reg.ground_truth_error is not None:
        g = reg.ground_truth_error
        table.add_row("error vs ground truth", f"{_mm(g['translation_m'])}, "
                                               f"{g['rotation_deg']:.3f} deg")
    steps = ", ".join(f"{k} {v:.2f}" for k, v in reg.timing_s.items() if k != "total")
    table.add_row("time", f"{reg.timing_s.get('total', 0.0):.2f} s ({steps})")
    if path is not None:
        table.add_row("written", str(path))
    return table
