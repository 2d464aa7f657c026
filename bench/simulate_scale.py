"""How fast ``hgcli simulate`` is, and how much memory it holds, at the issue's scales.

Cases (each in its own process, timed wall-clock, peak resident memory from the OS):

- scan-small / scan-big: ``make_scan`` alone at the paper's two densities (median of 3);
- 10min-60Hz-2hands-big: the target "under 30 s on this 2-core machine";
- 1h-60Hz-2hands-small: the target "a 1-hour session without holding more than a few
  hundred MB at once".

Run: ``.venv/bin/python bench/simulate_scale.py [--quick]`` (``--quick``: 2-minute and
6-minute sessions instead). Writes ``bench/results/simulate_scale.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HGCLI = [sys.executable, "-m", "hgcli"]
PEAK = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
SCAN = ("import sys, time; from hgcli.sim import SimulateConfig, make_scan; "
        "t = time.perf_counter(); s = make_scan(SimulateConfig(density=sys.argv[1])); "
        "print(time.perf_counter() - t, len(s.mesh.faces))")


def _measured(cmd: list[str]) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MB) and stdout of a command run in a child process."""
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", PEAK, *cmd], capture_output=True, text=True,
                         cwd=ROOT, check=False)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{res.stderr}")
    lines = res.stdout.strip().splitlines()
    return wall, int(lines[-1]) / 1024.0, "\n".join(lines[:-1])


def _du(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter sessions")
    args = ap.parse_args()
    rows: list[dict[str, object]] = []
    for density in ("small", "big"):
        runs = [_measured([sys.executable, "-c", SCAN, density]) for _ in range(3)]
        inner = [float(r[2].split()[0]) for r in runs]
        rows.append({"case": f"scan-{density}", "seconds": statistics.median(inner),
                     "peak_rss_mb": max(r[1] for r in runs),
                     "triangles": int(runs[0][2].split()[1])})
    long_s = 360 if args.quick else 3600
    mid_s = 120 if args.quick else 600
    cases = [
        (f"{mid_s // 60}min-60Hz-2hands-big", mid_s, "big"),
        (f"{long_s // 60}min-60Hz-2hands-small", long_s, "small"),
    ]
    tmp = Path(tempfile.mkdtemp(prefix="hgcli-bench-sim-"))
    try:
        for name, dur, density in cases:
            out = tmp / name
            wall, rss, text = _measured([*HGCLI, "simulate", str(out), "--scenario", "stress",
                                         "--duration-s", str(dur), "--hand-rate-hz", "60",
                                         "--density", density, "--json"])
            info = json.loads(text)
            rows.append({"case": name, "seconds": wall, "peak_rss_mb": rss,
                         "frames": info["frames"], "triangles": info["triangles"],
                         "contacts": info["contacts"], "size_mb": _du(out),
                         "frames_per_s": info["frames"] / wall})
            shutil.rmtree(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"{'case':32} {'seconds':>8} {'peak MB':>8} {'frames':>8} {'triangles':>10} "
          f"{'size MB':>8}")
    for r in rows:
        print(f"{r['case']!s:32} {float(r['seconds']):8.2f} {float(r['peak_rss_mb']):8.0f} "
              f"{r.get('frames', '-')!s:>8} {r.get('triangles', '-')!s:>10} "
              f"{float(r.get('size_mb', 0.0)):8.1f}")  # type: ignore[arg-type]
    out_json = ROOT / "bench" / "results" / "simulate_scale.json"
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps({"quick": args.quick, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
