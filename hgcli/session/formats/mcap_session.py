"""An MCAP written by ``hgcli export --format mcap``: the session it carries, rebuilt.

The ROS topics of such a file (a PointCloud2 mesh, hand markers) cannot give the session
back, so the exporter also stores the canonical session's own files as attachments named
``hgcli-session/<relative path>`` (:mod:`hgcli.io.mcap_export`). This importer reads those
attachments, checks every listed file against the SHA-256 in the embedded ``session.toml``
``[files]`` table, and yields the mesh, hands and head as stored: REP-103, metres, the
session's own clock (no conversion), with the manifest and ground truth alongside.
"""

from __future__ import annotations

import io
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from hgcli.errors import HgcliError
from hgcli.session.formats.base import (
    EmbeddedSession,
    Importer,
    RawHands,
    RawHead,
    RawMesh,
    ReadOptions,
    Recording,
    fail,
)

MAGIC = b"\x89MCAP0\r\n"
PREFIX = "hgcli-session/"  # the exporter's SESSION_PREFIX (kept here so sniffing stays light)
MANIFEST = "session.toml"
NOT_OURS = ("not an hgcli session MCAP: it has no hgcli-session attachments; export it "
            "with 'hgcli export --format mcap'")


def sniff(head: bytes, path: Path) -> bool:
    return head.startswith(MAGIC)


def _attachments(path: Path) -> dict[str, bytes]:
    """The ``hgcli-session/`` attachments by relative path; IngestError when unreadable."""
    from mcap.reader import make_reader

    try:
        fh = path.open("rb")
    except OSError as err:
        raise fail(path, f"cannot be read ({err.strerror or err})") from None
    try:
        with fh:
            reader = make_reader(fh)
            found = {a.name[len(PREFIX):]: a.data for a in reader.iter_attachments()
                     if a.name.startswith(PREFIX)}
    except Exception as err:  # mcap raises many types (even OSError on a seek before the
        # start) on a cut or damaged file: all mean the same to the user
        raise fail(path, f"is a truncated or corrupt MCAP ({type(err).__name__}: {err})",
                   hint="export it again with 'hgcli export --format mcap'") from None
    for rel in found:
        _safe(path, rel)
    return found


def _safe(path: Path, rel: str) -> str:
    """``rel`` when it is a plain path inside a session; the whole file is refused otherwise,
    so a crafted attachment name can never make ingest write outside its --out."""
    from hgcli.containment import relative_path
    from hgcli.errors import IngestError

    relative_path(rel, f"{path}: attachment {PREFIX}{rel}", error=IngestError)
    return rel


def _ground_truth_file(rel: str) -> bool:
    """The ground truth is its table and flat ``ground_truth/*.npy`` arrays, nothing else."""
    if rel == "ground_truth.toml":
        return True
    parts = rel.split("/")
    return len(parts) == 2 and parts[0] == "ground_truth" and parts[1].endswith(".npy")


def _npy(path: Path, rel: str, data: bytes) -> np.ndarray:
    try:
        arr: np.ndarray = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as err:  # numpy raises ValueError / EOFError / ... on a bad .npy
        raise fail(path, f"attachment {PREFIX}{rel} is not a valid .npy array ({err})"
                   ) from None
    return arr


def read(path: Path, options: ReadOptions) -> Recording:
    import hashlib

    from hgcli.session.ply import read_hgcli_ply
    from hgcli.session.store import manifest_from_dict

    files = _attachments(path)
    if MANIFEST not in files:
        raise fail(path, NOT_OURS)
    try:
        doc = tomllib.loads(files[MANIFEST].decode("utf-8"))
        manifest = manifest_from_dict(doc, path)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise fail(path, f"attachment {PREFIX}{MANIFEST} is not valid TOML ({err})") from None
    except HgcliError as err:
        raise fail(path, f"attachment {PREFIX}{MANIFEST}: {err.message}") from None
    listed = doc.get("files")
    if not isinstance(listed, dict):
        raise fail(path, f"attachment {PREFIX}{MANIFEST} has no [files] table")
    by_role: dict[str, bytes] = {}
    for role, entry in listed.items():
        if not isinstance(entry, dict) or "path" not in entry or "sha256" not in entry:
            raise fail(path, f"attachment {PREFIX}{MANIFEST}: [files] {role} is malformed")
        rel = _safe(path, str(entry["path"]))
        if rel not in files:
            raise fail(path, f"attachment {PREFIX}{rel} is missing",
                       hint="export the session again with 'hgcli export --format mcap'")
        digest = hashlib.sha256(files[rel]).hexdigest()
        if digest != entry["sha256"]:
            raise fail(path, f"attachment {PREFIX}{rel} fails its checksum (SHA-256 "
                       f"{digest[:12]}..., session.toml says {str(entry['sha256'])[:12]}...)",
                       hint="the file is damaged: export the session again")
        by_role[str(role)] = files[rel]
    need = {"spatial_mesh", "hands_t_ns", "hands_position", "hands_orientation",
            "hands_radius", "hands_flags", "head_t_ns", "head_position", "head_orientation"}
    missing = sorted(need - set(by_role))
    if missing:
        raise fail(path, f"attachment {PREFIX}{MANIFEST} [files] lacks {', '.join(missing)}")
    with tempfile.TemporaryDirectory() as tmp:
        ply = Path(tmp) / "spatial_mesh.ply"
        ply.write_bytes(by_role["spatial_mesh"])
        try:
            mesh = read_hgcli_ply(ply)
        except ValueError as err:
            raise fail(path, f"attachment {PREFIX}spatial_mesh.ply is corrupt ({err})"
                       ) from None
    if mesh is None:
        raise fail(path, f"attachment {PREFIX}spatial_mesh.ply is not in hgcli's PLY layout")
    arr = {role: _npy(path, role, data) for role, data in by_role.items()
           if role != "spatial_mesh"}
    hands = RawHands(t_ns=arr["hands_t_ns"], position=arr["hands_position"],
                     orientation=arr["hands_orientation"], radius=arr["hands_radius"],
                     flags=arr["hands_flags"])
    head = RawHead(t_ns=arr["head_t_ns"], position=arr["head_position"],
                   orientation=arr["head_orientation"])
    extra = {rel: data for rel, data in files.items() if _ground_truth_file(rel)}
    return Recording(
        source_frame="rep103", units_m=1.0, mesh=RawMesh(vertices=mesh[0], faces=mesh[1]),
        hands=hands, head=head,
        details={"session": manifest.name, "schema_version": manifest.schema_version,
                 "attachments": len(files), "ground_truth": bool(extra)},
        embedded=EmbeddedSession(manifest=manifest, extra_files=extra),
    )


IMPORTER = Importer(
    name="mcap-session",
    description="MCAP from 'hgcli export --format mcap' (the session in its attachments)",
    provides=frozenset({"mesh", "hands", "head"}),
    suffixes=(".mcap",),
    sniff=sniff,
    read=read,
)
