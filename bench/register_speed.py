"""Seeded registration of a big scan in one process: this branch against main, side by side.

The scans are made once here (``hgcli.sim.make_scan``, the paper's big density, both scan
models, tables 2-30 cm away, the seed 0-30 cm / 0-60 deg off) and saved; two worker
processes then register them in turn, one importing this tree's ``hgcli`` and one a clean
copy of main's (``git archive``), both with this venv's libraries. Each worker registers
every scan once untimed (first-call costs: kernels, caches), then ``--runs`` times timed,
the two workers taking turns registration by registration, so both see the same load.
Wall and CPU seconds of ``register_scan`` alone (the scan and the robot already in
memory), medians.

    .venv/bin/python bench/register_speed.py [--runs 5] [--base main]

Writes bench/results/register_speed.json. The machine is shared: read the medians and
the ratio measured in the same run, and the load average printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: what a worker runs: the tree it imports hgcli from is its PYTHONPATH. It loads the
#: scans, registers each once per method untimed (first-call costs), says "ready", then
#: answers each line "METHOD INDEX" with one registration's timing as a JSON line.
WORKER = """
import json, sys, time
import numpy as np
from hgcli.registration import RegisterConfig
from hgcli.registration.pipeline import register_scan
from hgcli.robot import load_robot
from hgcli.session.model import SpatialMesh
robot = load_robot("kr5_arc")
scans = []
for path in sys.argv[2:]:
    z = np.load(path)
    scans.append((SpatialMesh(z["vertices"], z["faces"]), z["joints"], z["seed"], z["truth"]))
cfgs = {m: RegisterConfig(method=m, density="big") for m in sys.argv[1].split(",")}
for cfg in cfgs.values():
    for mesh, joints, seed, truth in scans:
        register_scan(mesh, robot, joints, seed, cfg)
print("ready", flush=True)
for line in sys.stdin:
    method, index = line.split()
    mesh, joints, seed, truth = scans[int(index)]
    t, c = time.perf_counter(), time.process_time()
    reg = register_scan(mesh, robot, joints, seed, cfgs[method], true_base2world=truth)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    print(json.dumps({"wall": wall, "cpu": cpu, "ok": bool(reg.success),
                      "t_err_m": reg.ground_truth_error["translation_m"]}), flush=True)
"""


def make_scans(folder: Path, cells: int, rng_seed: int) -> list[Path]:
    """Big scans on both scan models, saved for the workers; their seeds drawn here."""
    from bench.register_table1 import cell_config, draw_seed
    from hgcli.robot import load_robot
    from hgcli.sim import make_scan

    robot = load_robot("kr5_arc")
    rng = np.random.default_rng(rng_seed)
    paths = []
    for scan_model in ("sdf", "tsdf"):
        for i in range(cells):
            scan = make_scan(cell_config(i, "big", scan_model, rng_seed), robot=robot)
            seed, _, _ = draw_seed(scan.robot_base2world, rng)
            path = folder / f"{scan_model}_{i}.npz"
            np.savez(path, vertices=scan.mesh.vertices, faces=scan.mesh.faces,
                     joints=np.asarray(scan.joints, float), seed=seed,
                     truth=scan.robot_base2world)
            paths.append(path)
    return paths


def export_tree(rev: str, folder: Path) -> Path:
    """A clean copy of ``rev``'s files (nothing checked out, no other worktree touched)."""
    archive = folder / "base.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), rev], check=True)
    tree = folder / "base"
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    return tree


class Worker:
    """A process registering with one tree's hgcli, one registration per request."""

    def __init__(self, tree: Path, methods: str, scans: list[Path]) -> None:
        env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONDONTWRITEBYTECODE": "1"}
        self.tree = tree
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER, methods, *map(str, scans)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, env=env, cwd=str(tree))

    def read(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the worker on {self.tree} stopped (exit {self.proc.wait()})")
        return line

    def ready(self) -> None:
        while self.read().strip() != "ready":
            pass

    def register(self, method: str, index: int) -> dict[str, float]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{method} {index}\n")
        self.proc.stdin.flush()
        out: dict[str, float] = json.loads(self.read())
        return out

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=5, help="timed runs per scan and method")
    ap.add_argument("--cells", type=int, default=2, help="scans per scan model")
    ap.add_argument("--base", default="main", help="the revision to compare against")
    ap.add_argument("--methods", default="seeded,auto")
    ap.add_argument("--out", type=Path,
                    default=ROOT / "bench" / "results" / "register_speed.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    trees: dict[str, Path] = {}
    collected: dict[str, dict[str, dict[str, list[float]]]] = {}
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-regspeed-") as t:
        tmp = Path(t)
        scans = make_scans(tmp, args.cells, 11)
        trees = {"this branch": ROOT, args.base: export_tree(args.base, tmp)}
        workers = {name: Worker(tree, args.methods, scans) for name, tree in trees.items()}
        for w in workers.values():
            w.ready()
        # one registration each in turn: both trees see the same load at the same time
        for _ in range(args.runs):
            for method in args.methods.split(","):
                for index in range(len(scans)):
                    for name, w in workers.items():
                        rec = w.register(method, index)
                        into = collected.setdefault(name, {}).setdefault(method, {})
                        for key, value in rec.items():
                            into.setdefault(key, []).append(float(value))
        for w in workers.values():
            w.close()
    results: dict[str, object] = {
        "command": "python bench/register_speed.py " + " ".join(sys.argv[1:]),
        "scans": 2 * args.cells, "runs_per_scan": args.runs,
        "load_average_start": load_start, "load_average_end": os.getloadavg(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, shared",
        "wall_s": time.perf_counter() - t0, "trees": {}}
    table: dict[str, dict[str, object]] = {}
    for name, by_method in collected.items():
        for method, rec in by_method.items():
            table.setdefault(method, {})[name] = {
                "wall_median_s": statistics.median(rec["wall"]),
                "wall_p90_s": float(np.percentile(rec["wall"], 90)),
                "cpu_median_s": statistics.median(rec["cpu"]),
                "t_err_median_m": statistics.median(rec["t_err_m"]),
                "verdict_ok": float(np.mean(rec["ok"])), "samples": len(rec["wall"])}
    results["trees"] = table
    for method, by_tree in table.items():
        base = by_tree.get(args.base)
        for name, r in by_tree.items():
            ratio = "" if base is None or name == args.base else (
                f", {r['wall_median_s'] / base['wall_median_s']:.2f}x of {args.base}")  # type: ignore[operator]
            print(f"{method:7s} {name:12s} wall median {r['wall_median_s']:.3f} s "
                  f"(p90 {r['wall_p90_s']:.3f}), CPU {r['cpu_median_s']:.3f} s, "
                  f"t err {1000 * r['t_err_median_m']:.1f} mm, ok {100 * r['verdict_ok']:.0f} %"  # type: ignore[operator]
                  f"{ratio}")
    print(f"load average {load_start} -> {results['load_average_end']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
