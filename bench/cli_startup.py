"""How fast `hgcli --help` answers (target: well under 0.5 s), against bare Python start-up.

Run: .venv/bin/python bench/cli_startup.py [--runs 15]
Writes bench/results/cli_startup.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def timed(cmd: list[str], runs: int) -> list[float]:
    out = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        out.append(time.perf_counter() - start)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=15)
    args = parser.parse_args()
    bare = timed([sys.executable, "-c", "pass"], args.runs)
    cases = {
        "python -c pass": bare,
        "hgcli --help": timed([sys.executable, "-m", "hgcli", "--help"], args.runs),
        "hgcli robot fk --help": timed([sys.executable, "-m", "hgcli", "robot", "fk", "--help"],
                                       args.runs),
    }
    report = {name: {"median_s": statistics.median(t), "max_s": max(t),
                     "ratio_to_bare_python": statistics.median(t) / statistics.median(bare)}
              for name, t in cases.items()}
    print(f"{'command':28} {'median s':>9} {'max s':>7} {'x python':>9}")
    for name, r in report.items():
        print(f"{name:28} {r['median_s']:9.3f} {r['max_s']:7.3f} {r['ratio_to_bare_python']:9.1f}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "cli_startup.json").write_text(json.dumps({"runs": args.runs, "cases": report},
                                                         indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
