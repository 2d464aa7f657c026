"""How fast `hgcli ingest` reads a 10-minute 60 Hz recording, and how much memory it takes.

Writes (once, into --work) a 10-minute 60 Hz hl2ss spatial-input file, the same recording
as hgcli CSV, and a Device Portal OBJ of about 360,000 triangles; then ingests each
recording (with the OBJ) in a fresh process, --runs times, and reports the median wall
time of the ingest call and the child's peak RSS, beside a bare "import and load the
robot" process for the memory baseline. Targets (issue 3): a few seconds, a few hundred MB.

Run: .venv/bin/python bench/ingest_speed.py [--minutes 10] [--runs 3]
Writes bench/results/ingest_speed.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
RATE_HZ = 60.0

# The hl2ss spatial-input packet, written here from the published layout.
_JOINT = [("q", "<f4", (4,)), ("p", "<f4", (3,)), ("r", "<f4"), ("acc", "<i4")]
_PACKET = np.dtype([("ticks", "<u8"), ("size", "<u4"), ("valid", "<u4"), ("head", "<f4", (9,)),
                    ("eye", "<f4", (6,)), ("joints", _JOINT, (2, 26))])

_CHILD = """
import json, sys, time
from pathlib import Path
t0 = time.perf_counter()
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.robot import load_robot
load_robot("kr5_arc")
t1 = time.perf_counter()
files, out = [Path(p) for p in sys.argv[1:-1]], Path(sys.argv[-1])
if files:
    ingest(files, IngestConfig(), out, overwrite=True)
t2 = time.perf_counter()
# VmHWM: this process's own peak resident memory (getrusage can carry the parent's over fork).
hwm = next(l for l in open("/proc/self/status") if l.startswith("VmHWM"))
print(json.dumps({"import_s": t1 - t0, "ingest_s": t2 - t1,
                  "peak_rss_mb": int(hwm.split()[1]) / 1024}))
"""


def synthetic_hands(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Head (n, 9), joints (n, 2, 26, 8: q xyzw, p xyz, radius), validity mask (n,)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    head = np.zeros((n, 9), np.float32)
    head[:, 0:3] = np.stack([0.2 * np.sin(0.1 * t), 1.6 + 0.02 * np.sin(t), -0.1 * t / t[-1]], 1)
    head[:, 3:6] = [0.0, 0.0, -1.0]
    head[:, 6:9] = [0.0, 1.0, 0.0]
    joints = np.zeros((n, 2, 26, 8), np.float32)
    joints[..., 3] = 1.0
    wrist = np.stack([0.3 * np.sin(0.5 * t), 1.2 + 0.1 * np.cos(0.3 * t), -0.5 + 0 * t], 1)
    joints[..., 4:7] = (wrist[:, None, None, :] + rng.normal(0, 0.05, (1, 2, 26, 3))
                        ).astype(np.float32)
    joints[:, 1, :, 4] += 0.3
    joints[..., 7] = 0.01
    valid = np.full(n, 0xF, np.uint32)
    lost = rng.random(n) < 0.03  # 3 % dropouts, each hand
    valid[lost] &= ~np.uint32(0x4)
    valid[np.roll(lost, 7)] &= ~np.uint32(0x8)
    return head, joints, valid


def write_hl2ss(path: Path, head: np.ndarray, joints: np.ndarray, valid: np.ndarray) -> None:
    n = len(head)
    pk = np.zeros(n, _PACKET)
    pk["ticks"] = 10**12 + np.rint(np.arange(n) * 1e7 / RATE_HZ).astype(np.uint64)
    pk["size"] = _PACKET.itemsize - 12
    pk["valid"] = valid
    pk["head"] = head
    pk["joints"]["q"] = joints[..., 0:4]
    pk["joints"]["p"] = joints[..., 4:7]
    pk["joints"]["r"] = joints[..., 7]
    header = b"HL2SSV23" + np.uint16(3812).tobytes() + np.uint32(0).tobytes()
    path.write_bytes(header + pk.tobytes())


def write_csv(path: Path, head: np.ndarray, joints: np.ndarray, valid: np.ndarray) -> None:
    names = [f"j{k}" for k in range(26)]
    cols = ["t_s"] + [f"head_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    for side in ("left", "right"):
        cols += [f"{side}_tracked"]
        cols += [f"{side}_{j}_{f}" for j in names for f in ("x", "y", "z", "qx", "qy", "qz",
                                                             "qw", "radius")]
    n = len(head)
    table = np.empty((n, len(cols)))
    table[:, 0] = np.arange(n) / RATE_HZ
    table[:, 1:4] = head[:, 0:3]
    table[:, 4:8] = [0.0, 0.0, 0.0, 1.0]
    col = 8
    for h, bit in ((0, 0x4), (1, 0x8)):
        table[:, col] = (valid & bit) != 0
        per = joints[:, h][..., [4, 5, 6, 0, 1, 2, 3, 7]].reshape(n, -1)
        table[:, col + 1:col + 1 + per.shape[1]] = per
        col += 1 + per.shape[1]
    with path.open("w") as fh:
        fh.write("# units: m\n# frame: yup_rh\n" + ",".join(cols) + "\n")
        np.savetxt(fh, table, fmt="%.5f", delimiter=",")


def write_obj(path: Path, cells: int = 300, objects: int = 2) -> int:
    """A Device Portal-style OBJ of wavy grid surfaces; returns the triangle count."""
    lines: list[str] = []
    base = 0
    g = np.arange(cells + 1)
    for o in range(objects):
        x, z = np.meshgrid(g * (4.0 / cells), g * (4.0 / cells))
        y = 0.05 * np.sin(3 * x) * np.cos(2 * z) + o * 1.5
        verts = np.stack([x.ravel() - 2, y.ravel(), z.ravel() - 4], 1)
        i = np.arange(cells)[:, None] * (cells + 1) + np.arange(cells)[None, :]
        a, b, c, d = i.ravel(), i.ravel() + 1, i.ravel() + cells + 1, i.ravel() + cells + 2
        faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]) + base + 1
        lines.append(f"o Object.{o + 1}")
        lines += [f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}" for p in verts]
        lines += ["vn 0 1 0"] * len(verts)
        lines += [f"f {p}//{p} {q}//{q} {r}//{r}" for p, q, r in faces]
        base += len(verts)
    path.write_text("\n".join(lines) + "\n")
    return 2 * cells * cells * objects


def run_child(args: list[str]) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", _CHILD, *args], check=True,
                         capture_output=True, text=True)
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--work", type=Path, default=None, help="folder for the inputs")
    parser.add_argument("--write-only", action="store_true",
                        help="only write the recordings into --work (for docs examples)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="hgcli-ingest-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    n = int(args.minutes * 60 * RATE_HZ)
    head, joints, valid = synthetic_hands(n)
    files = {"hl2ss": work / "si.bin", "csv": work / "hands.csv"}
    write_hl2ss(files["hl2ss"], head, joints, valid)
    write_csv(files["csv"], head, joints, valid)
    del head, joints, valid
    obj = work / "cell.obj"
    triangles = write_obj(obj)
    if args.write_only:
        print(f"wrote {', '.join(str(p) for p in (*files.values(), obj))}")
        return 0
    base = [run_child([str(work / "none")]) for _ in range(args.runs)]
    cases = {
        "imports + robot only": ([], base),
        f"hl2ss {args.minutes:g} min + OBJ": ([files["hl2ss"], obj], None),
        f"CSV {args.minutes:g} min + OBJ": ([files["csv"], obj], None),
        "OBJ only (mesh session)": ([obj], None),
    }
    report = {}
    for name, (inputs, done) in cases.items():
        runs = done or [run_child([*map(str, inputs), str(work / "session")])
                        for _ in range(args.runs)]
        report[name] = {
            "inputs_mb": sum(p.stat().st_size for p in inputs) / 1e6,
            "median_ingest_s": statistics.median(r["ingest_s"] for r in runs),
            "median_peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
        }
    base_rss = report["imports + robot only"]["median_peak_rss_mb"]
    print(f"{n} frames at {RATE_HZ:g} Hz, OBJ of {triangles} triangles, {args.runs} runs")
    print(f"{'case':28} {'input MB':>9} {'ingest s':>9} {'peak RSS MB':>12} {'over base':>10}")
    for name, r in report.items():
        r["peak_rss_over_base_mb"] = r["median_peak_rss_mb"] - base_rss
        print(f"{name:28} {r['inputs_mb']:9.1f} {r['median_ingest_s']:9.2f} "
              f"{r['median_peak_rss_mb']:12.0f} {r['peak_rss_over_base_mb']:10.0f}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "ingest_speed.json").write_text(json.dumps(
        {"frames": n, "rate_hz": RATE_HZ, "obj_triangles": triangles, "runs": args.runs,
         "cases": report}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
