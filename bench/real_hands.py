"""Benchmark: guidance with hands as fast as real ones, before (main) and after, side by side.

Sessions: the simulator's ``fast-push`` and ``release-while-moving`` (made by this
checkout, seed 5) in joint and ee mode, and the shipped sessions. Each is guided by two
interpreters, this checkout's ``.venv`` (after) and another checkout's (before: ``--before
/work/main/.venv/bin/python``), on its own copy of the session, and measured the same way
by bench/real_hands_run.py: lead and lag at the grasped point while engaged (median, p95),
the travel after release (max), re-anchors, and docs/guide.md's fidelity figures. (main's
ground-truth reader predates the contacts' ``rest_point``, so its copies drop that key.)
Writes bench/results/real_hands.json and prints a Markdown table.

Run: .venv/bin/python bench/real_hands.py [--before PYTHON] [--quick]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNNER = ROOT / "bench" / "real_hands_run.py"
CASES = (("fast-push", "joint"), ("fast-push", "ee"), ("release-while-moving", "joint"),
         ("release-while-moving", "ee"), ("kr5_push_a1", "joint"), ("kr5_tool_drag", "auto"))


def run(python: str, session: Path, mode: str) -> dict:
    done = subprocess.run([python, str(RUNNER), str(session), mode], capture_output=True,
                          text=True, check=False, cwd=tempfile.gettempdir())
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1:]}
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", default="/work/main/.venv/bin/python")
    ap.add_argument("--quick", action="store_true", help="joint mode and one scenario only")
    args = ap.parse_args()
    after = str(ROOT / ".venv" / "bin" / "python")
    cases = CASES[:1] if args.quick else CASES
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        made: dict[str, Path] = {}
        for name, _ in cases:
            if name in made:
                continue
            if (ROOT / "sessions" / name).is_dir():
                made[name] = ROOT / "sessions" / name
                continue
            out = Path(tmp) / "made" / name
            subprocess.run([after, "-m", "hgcli", "simulate", str(out), "--scenario", name,
                            "--seed-rng", "5"], check=True, capture_output=True)
            made[name] = out
        for name, mode in cases:
            result = {"session": name, "mode": mode}
            for label, python in (("before", args.before), ("after", after)):
                copy = Path(tmp) / label / f"{name}-{mode}"
                shutil.copytree(made[name], copy)
                if label == "before":
                    gt = copy / "ground_truth.toml"
                    gt.write_text(re.sub(r"(?ms)^rest_point = \[.*?\]\n", "", gt.read_text()))
                result[label] = run(python, copy, mode)
            rows.append(result)
            print(json.dumps(result), flush=True)
    (ROOT / "bench" / "results").mkdir(exist_ok=True)
    (ROOT / "bench" / "results" / "real_hands.json").write_text(json.dumps(rows, indent=1))
    keys = (("lead_median_m", "lead median mm", 1e3), ("lead_p95_m", "lead p95 mm", 1e3),
            ("lag_median_m", "lag median mm", 1e3), ("lag_p95_m", "lag p95 mm", 1e3),
            ("release_travel_max_m", "travel after release max mm", 1e3),
            ("reanchors", "re-anchors", 1), ("fidelity_median_m", "fidelity median mm", 1e3),
            ("fidelity_p95_m", "fidelity p95 mm", 1e3))
    print("| session, mode | " + " | ".join(k[1] for k in keys) + " |")
    print("|---" * (len(keys) + 1) + "|")

    def cell(r: dict, key: str, scale: float) -> str:
        v = r.get(key)
        return "–" if v is None else (f"{v * scale:.1f}" if scale != 1 else str(v))

    for r in rows:
        parts = [f"{cell(r['before'], k, s)} → {cell(r['after'], k, s)}" for k, _, s in keys]
        print(f"| {r['session']}, {r['mode']} | " + " | ".join(parts) + " |")


if __name__ == "__main__":
    sys.exit(main())
