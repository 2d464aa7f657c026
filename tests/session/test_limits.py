"""Oversized inputs fail fast with one clear line, before the memory is spent.

A 400 MB OBJ of 50 M triangles once passed 12 GB of memory, and a 100 MB IWER capture of
3 M frames 8 GB, with no message before the OOM killer. Each file is written here in
chunks (never whole in memory), then ingested by a separate ``hgcli`` process whose peak
memory (``ru_maxrss`` of a fresh parent) and CPU time are measured. CPU time, not wall
time: on a machine shared by many builds the wall clock measures the neighbours.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hgcli.session.formats.base import json_outline

MEASURE = """
import resource, subprocess, sys
res = subprocess.run(sys.argv[1:], capture_output=True, text=True)
sys.stdout.write(res.stderr)
use = resource.getrusage(resource.RUSAGE_CHILDREN)
print(f"code={res.returncode} maxrss_kb={use.ru_maxrss} cpu_s={use.ru_utime + use.ru_stime}")
"""


def _ingest_measured(tmp_path: Path, *files: Path) -> tuple[int, str, float, float]:
    """(exit code, stderr, CPU seconds, peak MB) of ``hgcli ingest FILES --out``."""
    res = subprocess.run([sys.executable, "-c", MEASURE, sys.executable, "-m", "hgcli",
                          "ingest", *map(str, files), "--out", str(tmp_path / "s")],
                         capture_output=True, text=True, timeout=600, check=False)
    *err, tail = res.stdout.strip().splitlines()
    fields = dict(kv.split("=") for kv in tail.split())
    return (int(fields["code"]), "\n".join(err), float(fields["cpu_s"]),
            int(fields["maxrss_kb"]) / 1024)


def _write_chunks(path: Path, head: bytes, unit: bytes, count: int, tail: bytes = b"") -> None:
    block = unit * 100_000
    with path.open("wb") as fh:
        fh.write(head)
        for _ in range(count // 100_000):
            fh.write(block)
        fh.write(unit * (count % 100_000))
        fh.write(tail)


def test_a_400_mb_obj_fails_in_seconds_and_little_memory(tmp_path: Path) -> None:
    obj = tmp_path / "huge.obj"
    verts = b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    _write_chunks(obj, verts, b"f 1 2 3\n", 50_000_000)
    assert obj.stat().st_size > 400e6
    code, err, seconds, peak_mb = _ingest_measured(tmp_path, obj)
    obj.unlink()
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "50,000,000 faces" in lines[0] and "max_triangles" in lines[0]
    assert seconds < 5.0 and peak_mb < 1024, (seconds, peak_mb)
    assert not (tmp_path / "s").exists()


def test_a_100_mb_iwer_capture_fails_in_seconds_and_little_memory(tmp_path: Path) -> None:
    capture = tmp_path / "huge.json"
    frame = b"[16.667,0.000,1.600,0.000,0.000,0.000,0.000,1.0],"
    _write_chunks(capture, b'{"schema": [], "frames": [', frame, 2_100_000,
                  b"[0,0,0,0,0,0,0,1]]}")
    assert capture.stat().st_size > 100e6
    code, err, seconds, peak_mb = _ingest_measured(tmp_path, capture)
    capture.unlink()
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "2,100,001 frames" in lines[0] and "max_frames" in lines[0]
    assert seconds < 5.0 and peak_mb < 1024, (seconds, peak_mb)


def test_a_file_beyond_the_size_limit_is_refused_unread(tmp_path: Path) -> None:
    big = tmp_path / "sparse.obj"
    with big.open("wb") as fh:  # sparse: 3 GB on paper, nothing on disk
        fh.truncate(3_000_000_000)
    code, err, seconds, peak_mb = _ingest_measured(tmp_path, big)
    assert code == 1 and "more than the limit of 2,048 MB" in err, err
    assert seconds < 5.0 and peak_mb < 300


def test_a_capture_nested_too_deep_is_refused_before_decoding(tmp_path: Path) -> None:
    capture = tmp_path / "deep.json"
    capture.write_bytes(b'{"schema": [], "frames": ' + b"[" * 100_000 + b"]" * 100_000 + b"}")
    code, err, _, _ = _ingest_measured(tmp_path, capture)
    assert code == 1 and "nests 100001 deep" in err, err


@pytest.mark.parametrize("text", [b'{"a": [[1, 2], [3]], "b": {"c": [[]]}}',
                                  b'{"frames": [[1], [2, [3]]]}', b"[]", b""])
def test_the_outline_matches_the_decoded_json(text: bytes) -> None:
    def depth(v: object) -> int:
        if isinstance(v, list):
            return 1 + max((depth(x) for x in v), default=0)
        if isinstance(v, dict):
            return 1 + max((depth(x) for x in v.values()), default=0)
        return 0

    def lists_at_three(v: object, level: int = 1) -> int:
        here = int(isinstance(v, list) and level == 3)
        kids = v if isinstance(v, list) else list(v.values()) if isinstance(v, dict) else []
        return here + sum(lists_at_three(x, level + 1) for x in kids)

    doc = json.loads(text) if text else None
    got = json_outline(text, chunk=3)  # chunks smaller than the text: the carry is tested
    assert got == ((depth(doc), lists_at_three(doc)) if text else (0, 0))
    assert isinstance(np.frombuffer(text, np.uint8), np.ndarray)
