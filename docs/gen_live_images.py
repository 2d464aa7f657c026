"""Make docs/images/live_page.png: the headset page in Debian's headless chromium, with
IWER in place of a headset, mid-drag (the tool's zone engaged, the hologram moving).

    .venv/bin/python docs/gen_live_images.py
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.live.captures import capture, start_session  # noqa: E402
from tests.live.harness import LiveRun, drive_page  # noqa: E402


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="hgcli-live-image-"))
    start, t, right = start_session(tmp / "start", seconds=2.0)
    run = LiveRun(tmp / "out", start)
    shot = tmp / "mid.png"
    drive_page(run.url, capture(t, right), tmp, screenshotAfterFrames=int(len(t) * 0.7),
               screenshotMid=str(shot), viewport={"width": 960, "height": 640})
    run.finish()
    out = ROOT / "docs" / "images" / "live_page.png"
    shutil.copyfile(shot, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
