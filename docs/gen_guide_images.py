"""Render docs/images/guide_trajectory.png: a guided trajectory against its limits.

Run: .venv/bin/python docs/gen_guide_images.py  (headless; Pillow and numpy only). It
copies the shipped session sessions/kr5_push_a1 to a temporary folder, guides it with the
simulator's base pose, and plots, over time: the joint angles that moved with their
limits, each joint's speed as a share of its limit, and the fastest link point's speed
against the 250 mm/s hand-guiding limit, with the engage/release events.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hgcli.guidance.config import GuideConfig  # noqa: E402
from hgcli.guidance.pipeline import guide_session  # noqa: E402
from hgcli.guidance.safety import check_commands  # noqa: E402
from hgcli.guidance.zones import build_zones  # noqa: E402
from hgcli.robot import load_robot  # noqa: E402

W, H, PAD_L, PAD_R = 1100, 760, 90, 30
PANELS = ((40, 270), (300, 500), (530, 730))
COLORS = [(230, 120, 0), (0, 110, 200), (30, 160, 60), (170, 40, 160), (200, 40, 40),
          (90, 90, 90)]


def _axes(draw: ImageDraw.ImageDraw, top: int, bottom: int, lo: float, hi: float,
          label: str, t_end: float) -> tuple[float, float]:
    draw.rectangle([PAD_L, top, W - PAD_R, bottom], outline=(0, 0, 0))
    for k in range(5):
        v = lo + (hi - lo) * k / 4
        y = bottom - (bottom - top) * k / 4
        draw.line([PAD_L - 4, y, PAD_L, y], fill=(0, 0, 0))
        draw.text((8, y - 6), f"{v:.3g}", fill=(0, 0, 0))
    for s in range(0, int(t_end) + 1, 2):
        x = PAD_L + (W - PAD_L - PAD_R) * s / t_end
        draw.line([x, bottom, x, bottom + 4], fill=(0, 0, 0))
        draw.text((x - 6, bottom + 6), f"{s}", fill=(0, 0, 0))
    draw.text((PAD_L + 6, top + 4), label, fill=(0, 0, 0))
    return lo, hi


def _line(draw: ImageDraw.ImageDraw, t: np.ndarray, y: np.ndarray, top: int, bottom: int,
          lo: float, hi: float, t_end: float, color: tuple[int, int, int],
          width: int = 2) -> None:
    xs = PAD_L + (W - PAD_L - PAD_R) * t / t_end
    ys = bottom - (bottom - top) * (np.clip(y, lo, hi) - lo) / (hi - lo)
    draw.line(list(zip(xs.tolist(), ys.tolist(), strict=True)), fill=color, width=width)


def main() -> None:
    robot = load_robot("kr5_arc")
    cfg = GuideConfig()
    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "kr5_push_a1"
        shutil.copytree(ROOT / "sessions" / "kr5_push_a1", session)
        traj = guide_session(session, cfg, base2world=np.eye(4))
    t = (traj.t_ns - traj.t_ns[0]) / 1e9
    t_end = float(t[-1])
    report = check_commands(robot, build_zones(robot, cfg.zone_margin_m), cfg,
                            traj.position.copy(), traj.velocity, traj.acceleration)
    img = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    moved = np.flatnonzero(np.ptp(traj.position, axis=0) > 1e-4)
    deg = np.degrees(traj.position)
    lo = float(min(deg[:, moved].min(), *np.degrees(robot.lower[moved])) - 5)
    hi = float(max(deg[:, moved].max(), *np.degrees(robot.upper[moved])) + 5)
    top, bottom = PANELS[0]
    _axes(draw, top, bottom, lo, hi, "joint angle (deg); dashed: limits", t_end)
    for j in moved:
        c = COLORS[j % len(COLORS)]
        _line(draw, t, deg[:, j], top, bottom, lo, hi, t_end, c)
        for lim in (np.degrees(robot.lower[j]), np.degrees(robot.upper[j])):
            y = bottom - (bottom - top) * (lim - lo) / (hi - lo)
            for x in range(PAD_L, W - PAD_R, 14):
                draw.line([x, y, x + 7, y], fill=c, width=1)
        draw.text((W - PAD_R - 90, top + 6 + 14 * int(j)), robot.joint_names[j], fill=c)
    top, bottom = PANELS[1]
    _axes(draw, top, bottom, 0.0, 1.0, "|joint velocity| / limit", t_end)
    share = np.abs(traj.velocity) / robot.max_velocity
    for j in moved:
        _line(draw, t, share[:, j], top, bottom, 0.0, 1.0, t_end, COLORS[j % len(COLORS)])
    top, bottom = PANELS[2]
    cap = cfg.cartesian_speed_limit_m_s * 1e3
    _axes(draw, top, bottom, 0.0, 300.0, "fastest link point (mm/s); red: the limit", t_end)
    _line(draw, t, report.link_speed * 1e3, top, bottom, 0.0, 300.0, t_end, (0, 0, 0), 1)
    y = bottom - (bottom - top) * cap / 300.0
    draw.line([PAD_L, y, W - PAD_R, y], fill=(220, 0, 0), width=2)
    for e in traj.events:
        if e.kind not in ("engage", "release"):
            continue
        x = PAD_L + (W - PAD_L - PAD_R) * (e.t_ns - traj.t_ns[0]) / 1e9 / t_end
        for top_, bottom_ in PANELS:
            draw.line([x, top_, x, bottom_], fill=(150, 150, 150), width=1)
        draw.text((x + 3, PANELS[0][0] - 14), e.kind, fill=(90, 90, 90))
    draw.text((W // 2 - 20, H - 22), "time (s)", fill=(0, 0, 0))
    out = ROOT / "docs" / "images" / "guide_trajectory.png"
    img.save(out, optimize=True)
    print(out, report.to_dict())


if __name__ == "__main__":
    main()
