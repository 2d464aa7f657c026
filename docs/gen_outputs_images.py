"""Render the pictures of docs/outputs.md headless (hgcli.render), from a simulated session.

Usage: ``.venv/bin/python docs/gen_outputs_images.py`` (about a minute): simulates the
``two-hands`` scenario, runs register and guide through ``hgcli run``, then renders the
robot and hands at three moments a hand holds a link, and the registration residuals.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from PIL import Image

from hgcli.batch import RunConfig, RunOptions, run_batch
from hgcli.io.snapshot import engaged_times, load_scene, render_frame
from hgcli.sim import simulate
from hgcli.sim.config import SimulateConfig

OUT = Path(__file__).resolve().parent / "images"


def small(image: Image.Image) -> Image.Image:
    """A 128-colour palette: the pictures stay small in the repository."""
    return image.convert("P", palette=Image.Palette.ADAPTIVE, colors=128)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        session = simulate(SimulateConfig(scenario="two-hands", seed_rng=1), Path(tmp) / "cell")
        report = run_batch([str(session)], RunOptions(None, RunConfig(
            formats=("mcap",), replay=False, max_tracking_error_m=1.0), None))
        if not report["sessions"][0]["stages"].get("guide", {}).get("ok"):
            sys.exit(f"guide failed: {report['sessions'][0]['stages']}")
        scene = load_scene(session)
        frames = [render_frame(scene, t, width=600, height=450)
                  for t in engaged_times(scene, 3)]
        strip = Image.new("RGB", (sum(f.width for f in frames), frames[0].height), "white")
        x = 0
        for f in frames:
            strip.paste(f, (x, 0))
            x += f.width
        OUT.mkdir(exist_ok=True)
        small(strip).save(OUT / "outputs_replay_frames.png", optimize=True)
        small(render_frame(scene, engaged_times(scene, 1)[0], residuals=True, width=800,
                           height=600)).save(OUT / "outputs_residuals.png", optimize=True)
    print(f"wrote {OUT / 'outputs_replay_frames.png'} and {OUT / 'outputs_residuals.png'}")


if __name__ == "__main__":
    main()
