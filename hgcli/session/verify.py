"""Checking a session's files against the SHA-256 its manifest (or an artifact) records.

Hashing every file of a big session takes more than a second, and each stage of a
``hgcli run`` (and each of its processes) used to pay it again. So when a file's hash
matches, its stat stamp (size, mtime_ns, ctime_ns, inode, device) is recorded with that
hash, in this process and in the session's sidecar ``verified.toml``
(docs/session-format.md). A later check trusts the file while its stamp and the expected
hash are unchanged, and hashes it again as soon as either differs. Writing a file changes
its ctime, which no user call can set back, so even a same-size, same-mtime rewrite is
hashed again; ``hgcli check`` (``full=True``) hashes everything regardless.

``HGCLI_VERIFY=full`` in the environment turns the stamps off (every check hashes), as
hgcli did before; benchmarks use it for the side-by-side comparison.
"""

from __future__ import annotations

import hashlib
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from hgcli.errors import SessionError

SIDECAR = "verified.toml"
SIDECAR_SCHEMA = 1
Stamp = tuple[int, int, int, int, int]

# Per process: resolved path -> (stamp, sha256) of files verified here.
_known: dict[str, tuple[Stamp, str]] = {}
# What this process did: files hashed, bytes hashed, files trusted by their stamp.
_counts = {"hashed": 0, "hashed_bytes": 0, "trusted": 0}


def sha256_file(path: Path, chunk: int = 1 << 22) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    _counts["hashed"] += 1
    _counts["hashed_bytes"] += path.stat().st_size
    return h.hexdigest()


def stamps_enabled() -> bool:
    """False when ``HGCLI_VERIFY=full`` asks for a full hash at every check."""
    return os.environ.get("HGCLI_VERIFY", "") != "full"


def verification_counts() -> dict[str, int]:
    """Files hashed, bytes hashed and files trusted by their stamp, in this process."""
    return dict(_counts)


def stamp_of(path: Path) -> Stamp:
    """(size, mtime_ns, ctime_ns, inode, device): changes whenever the file is rewritten."""
    st = path.stat()
    return (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)


@dataclass(frozen=True)
class FileCheck:
    """One listed file: its path relative to the session, and what was found."""

    rel: str
    ok: bool
    hashed: bool
    problem: str = ""


def _read_sidecar(session_dir: Path) -> dict[str, tuple[Stamp, str]]:
    try:
        doc = tomllib.loads((session_dir / SIDECAR).read_text(encoding="utf-8"))
        out: dict[str, tuple[Stamp, str]] = {}
        if doc.get("schema_version") != SIDECAR_SCHEMA:
            return out
        for rel, e in doc.get("files", {}).items():
            stamp = (int(e["size"]), int(e["mtime_ns"]), int(e["ctime_ns"]),
                     int(e["inode"]), int(e["device"]))
            out[str(rel)] = (stamp, str(e["sha256"]))
        return out
    except (OSError, ValueError, KeyError, TypeError, AttributeError, tomllib.TOMLDecodeError):
        return {}  # a missing or damaged sidecar only means hashing again


def _write_sidecar(session_dir: Path, entries: dict[str, tuple[Stamp, str]]) -> None:
    import tomli_w

    from hgcli.atomic import write_bytes

    files = {rel: {"sha256": sha, "size": s[0], "mtime_ns": s[1], "ctime_ns": s[2],
                   "inode": s[3], "device": s[4]} for rel, (s, sha) in sorted(entries.items())}
    try:
        write_bytes(session_dir / SIDECAR, tomli_w.dumps(
            {"schema_version": SIDECAR_SCHEMA, "files": files}).encode())
    except Exception:  # a read-only session is still usable: it is hashed every time
        return


def verify_files(session_dir: Path, expected: dict[str, str], *, full: bool = False,
                 what: str = "session.toml", hint: str | None = None) -> list[FileCheck]:
    """Check each file ``expected`` maps (relative path -> SHA-256) and raise SessionError
    naming the first missing or corrupt one, unless ``full`` (then every file's result is
    returned, bad ones with their problem). ``what`` names where the hashes come from."""
    d = Path(session_dir)
    use_stamps = stamps_enabled() and not full
    sidecar = _read_sidecar(d) if stamps_enabled() else {}
    changed = False
    results: list[FileCheck] = []
    for rel, sha in expected.items():
        path = d / rel
        try:
            stamp = stamp_of(path)
        except OSError:
            problem = f"file is missing (listed in {what})"
            if not full:
                raise SessionError(f"{path}: {problem}", hint=hint) from None
            results.append(FileCheck(rel, False, False, problem))
            continue
        key = str(path.resolve())
        if use_stamps and (_known.get(key) == (stamp, sha) or sidecar.get(rel) == (stamp, sha)):
            _counts["trusted"] += 1
            _known[key] = (stamp, sha)
            results.append(FileCheck(rel, True, False))
            continue
        actual = sha256_file(path)
        if actual != sha:
            _known.pop(key, None)
            if sidecar.pop(rel, None) is not None:
                changed = True
            problem = f"file is corrupt (SHA-256 differs from {what})"
            if not full:
                if changed:
                    _write_sidecar(d, sidecar)
                raise SessionError(f"{path}: {problem}", hint=hint)
            results.append(FileCheck(rel, False, True, problem))
            continue
        _known[key] = (stamp, sha)
        if stamps_enabled() and sidecar.get(rel) != (stamp, sha):
            sidecar[rel] = (stamp, sha)
            changed = True
        results.append(FileCheck(rel, True, True))
    if changed:
        _write_sidecar(d, sidecar)
    return results
