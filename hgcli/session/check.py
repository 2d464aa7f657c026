"""``hgcli check``: every file of a session hashed against what lists it, stamps ignored.

Stages trust a file whose stat stamp is unchanged since it was last verified
(:mod:`hgcli.session.verify`); this check hashes every file regardless: the data files
against ``session.toml``, the cleaned cloud against ``registration.toml``, the trajectory
data against ``trajectory.toml``. Files that match get a fresh stamp in the sidecar.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hgcli.errors import HgcliError, SessionError
from hgcli.session.artifacts import REGISTRATION, TRAJECTORY_DATA, TRAJECTORY_META
from hgcli.session.store import MANIFEST, load_session, read_toml
from hgcli.session.verify import FileCheck, verify_files


@dataclass(frozen=True)
class SessionCheck:
    """Each listed file's result, by the file that lists it, and problems beyond hashes."""

    session: Path
    files: tuple[tuple[str, FileCheck], ...]
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems and all(f.ok for _, f in self.files)

    def to_dict(self) -> dict[str, Any]:
        return {"session": str(self.session), "ok": self.ok, "problems": list(self.problems),
                "files": [{"path": f.rel, "listed_in": where, "ok": f.ok,
                           "problem": f.problem} for where, f in self.files]}


def _listed(doc: dict[str, Any], key: str) -> tuple[str, str] | None:
    entry = doc.get(key)
    if isinstance(entry, dict) and "path" in entry:
        return str(entry["path"]), str(entry.get("sha256"))
    return None


def check_session(session_dir: Path | str) -> SessionCheck:
    """Hash every file the session's manifest and artifacts list; never trusts a stamp."""
    d = Path(session_dir)
    manifest = read_toml(d / MANIFEST, "the session manifest")
    files = manifest.get("files")
    if not isinstance(files, dict):
        raise SessionError(f"{d}: {MANIFEST} [files] is malformed")
    expected = {str(e.get("path", "")): str(e.get("sha256")) for e in files.values()
                if isinstance(e, dict)}
    results = [(MANIFEST, c) for c in verify_files(d, expected, full=True, what=MANIFEST)]
    problems: list[str] = []
    if (d / REGISTRATION).exists():
        cloud = _listed(read_toml(d / REGISTRATION, "the registration"), "cleaned_cloud")
        if cloud is not None:
            results += [(REGISTRATION, c) for c in verify_files(
                d, {cloud[0]: cloud[1]}, full=True, what=REGISTRATION)]
    if (d / TRAJECTORY_META).exists():
        meta = read_toml(d / TRAJECTORY_META, "the trajectory")
        data = _listed(meta, "data") or (TRAJECTORY_DATA, "")
        results += [(TRAJECTORY_META, c) for c in verify_files(
            d, {data[0]: data[1]}, full=True, what=TRAJECTORY_META)]
    if all(c.ok for _, c in results):
        try:  # shapes, types and time order, once the bytes are known good
            load_session(d, verify=False)
        except HgcliError as err:
            problems.append(str(err))
    return SessionCheck(d, tuple(results), tuple(problems))
