"""Read and write canonical session directories (layout: docs/session-format.md).

A session is written into a temporary folder beside its target and renamed into place at
the end, so an interrupted or failed write leaves nothing behind. Loading checks the
manifest, every listed file's SHA-256 and every array's shape and type, and says which file
is wrong and how.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from hgcli import __version__
from hgcli.atomic import atomic_dir
from hgcli.containment import inside, relative_path
from hgcli.errors import SessionError
from hgcli.frames import matrix_to_quat_xyzw, pose_to_transform
from hgcli.session.model import (
    N_HAND_JOINTS,
    SCHEMA_VERSION,
    HandTrack,
    HeadTrack,
    Manifest,
    Session,
    SourceFile,
    SpatialMesh,
)
from hgcli.session.ply import ply_bytes, read_hgcli_ply
from hgcli.session.verify import Stamp, sha256_file, stamp_of, stamps_enabled, verify_files

MANIFEST = "session.toml"
MESH_FILE = "spatial_mesh.ply"
HAND_ARRAYS = {
    "t_ns": (np.int64, ()),
    "position": (np.float32, (2, N_HAND_JOINTS, 3)),
    "orientation": (np.float32, (2, N_HAND_JOINTS, 4)),
    "radius": (np.float32, (2, N_HAND_JOINTS)),
    "flags": (np.uint8, (2, N_HAND_JOINTS)),
}
HEAD_ARRAYS = {
    "t_ns": (np.int64, ()),
    "position": (np.float32, (3,)),
    "orientation": (np.float32, (4,)),
}


def dumps_toml(data: dict[str, Any]) -> str:
    """TOML text for plain data (numpy scalars and arrays become Python numbers and lists)."""
    text: str = tomli_w.dumps(_plain(data))
    return text


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file, or raise SessionError naming the file and the problem."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SessionError(f"{path}: {what} is missing") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SessionError(f"{path}: {what} is not valid TOML: {err}") from None


def manifest_to_dict(m: Manifest, files: dict[str, dict[str, str]]) -> dict[str, Any]:
    origin = {} if m.clock_origin_ns is None else {"clock_origin_ns": int(m.clock_origin_ns)}
    return {
        "schema_version": m.schema_version,
        "name": m.name,
        "created_by": m.created_by,
        "hgcli_version": m.hgcli_version or __version__,
        **origin,
        "warnings": list(m.warnings),
        "robot": {
            "name": m.robot,
            "joint_names": list(m.joint_names),
            "joints_at_seed": [float(v) for v in m.joints_at_seed],
        },
        "seed": {
            "position": m.seed_base2world[:3, 3],
            "orientation_xyzw": matrix_to_quat_xyzw(m.seed_base2world[:3, :3]),
        },
        "rates": {"hands_hz": float(m.hand_rate_hz), "head_hz": float(m.head_rate_hz)},
        "files": files,
        "sources": [{"path": s.path, "sha256": s.sha256, "format": s.format} for s in m.sources],
    }


def _get(data: dict[str, Any], key: str, kind: type | tuple[type, ...], where: Path) -> Any:
    if key not in data:
        raise SessionError(f"{where}: {MANIFEST} lacks the key {key!r}")
    value = data[key]
    if not isinstance(value, kind):
        raise SessionError(f"{where}: {MANIFEST} key {key!r} has the wrong type")
    return value


def _clock_origin(data: dict[str, Any], where: Path) -> int | None:
    value = data.get("clock_origin_ns")
    if value is None:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise SessionError(f"{where}: {MANIFEST} key 'clock_origin_ns' must be a positive "
                           f"integer (ns since the Unix epoch), got {value!r}")
    return value


def manifest_from_dict(data: dict[str, Any], where: Path) -> Manifest:
    version = _get(data, "schema_version", int, where)
    if version != SCHEMA_VERSION:
        raise SessionError(f"{where}: session schema version {version} is not supported "
                           f"(this hgcli reads version {SCHEMA_VERSION})")
    robot = _get(data, "robot", dict, where)
    seed = _get(data, "seed", dict, where)
    rates = _get(data, "rates", dict, where)
    try:
        seed_pose = pose_to_transform(np.asarray(seed["position"], float),
                                      np.asarray(seed["orientation_xyzw"], float))
        names = tuple(str(n) for n in robot["joint_names"])
        joints = tuple(float(v) for v in robot["joints_at_seed"])
        sources = tuple(SourceFile(str(s["path"]), str(s["sha256"]), str(s["format"]))
                        for s in data.get("sources", []))
        manifest = Manifest(
            name=str(data.get("name", where.name)),
            robot=str(robot["name"]),
            joint_names=names,
            joints_at_seed=joints,
            seed_base2world=seed_pose,
            hand_rate_hz=float(rates["hands_hz"]),
            head_rate_hz=float(rates["head_hz"]),
            created_by=str(data.get("created_by", "")),
            hgcli_version=str(data.get("hgcli_version", "")),
            sources=sources,
            warnings=tuple(str(w) for w in data.get("warnings", [])),
            schema_version=version,
            clock_origin_ns=_clock_origin(data, where),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise SessionError(f"{where}: {MANIFEST} is incomplete or malformed ({err})") from None
    if len(names) != len(joints):
        raise SessionError(f"{where}: {MANIFEST} lists {len(names)} joint names but "
                           f"{len(joints)} joint values")
    if not np.all(np.isfinite(seed_pose)):
        raise SessionError(f"{where}: {MANIFEST} seed pose is not finite")
    return manifest


def _check_array(arr: np.ndarray, name: str, dtype: Any, tail: tuple[int, ...],
                 n: int | None, where: Path) -> None:
    if arr.dtype != np.dtype(dtype):
        raise SessionError(f"{where / name}: dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if arr.shape[1:] != tail or (n is not None and arr.shape[0] != n):
        want = ("N", *tail)
        raise SessionError(f"{where / name}: shape {arr.shape}, expected {want} "
                           f"with N = {n}")


def validate_tracks(hands: HandTrack, head: HeadTrack, where: Path) -> None:
    """Raise SessionError when track arrays are inconsistent or time does not increase."""
    n = len(hands)
    for key, (dtype, tail) in HAND_ARRAYS.items():
        _check_array(getattr(hands, key), f"hands/{key}.npy", dtype, tail, n, where)
    m = len(head)
    for key, (dtype, tail) in HEAD_ARRAYS.items():
        _check_array(getattr(head, key), f"head/{key}.npy", dtype, tail, m, where)
    for label, t in (("hands", hands.t_ns), ("head", head.t_ns)):
        if len(t) > 1 and np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise SessionError(f"{where / label}/t_ns.npy: time does not increase at sample "
                               f"{i + 1}")


def save_session(session: Session, out_dir: Path | str, *, overwrite: bool = False,
                 extra_files: dict[str, bytes] | None = None,
                 prewritten: dict[str, Path] | None = None) -> Path:
    """Write a session directory atomically and return its path.

    ``extra_files`` maps relative paths (e.g. ``ground_truth.toml``) to their bytes; they are
    written in the same atomic step but not listed in the manifest. ``prewritten`` maps
    track array paths (e.g. ``hands/position.npy``) to ``.npy`` files already written (for
    example chunk by chunk through ``np.lib.format.open_memmap``, so a long recording never
    sits in memory whole); they are moved into the session instead of being written from
    the session's arrays, which must be the same data (typically memory maps of them).
    """
    out = Path(out_dir)
    validate_tracks(session.hands, session.head, out)
    mesh = session.mesh
    if len(mesh.faces) == 0 or not np.all(np.isfinite(mesh.vertices)):
        raise SessionError(f"{out}: the spatial mesh is empty or not finite")
    for rel in extra_files or {}:  # before anything is written: a bad name writes nothing
        relative_path(rel, f"{out}: extra file", error=SessionError)
    with atomic_dir(out, overwrite=overwrite) as tmp:
        files: dict[str, dict[str, str]] = {}
        (tmp / MESH_FILE).write_bytes(ply_bytes(mesh.vertices, mesh.faces))
        files["spatial_mesh"] = {"path": MESH_FILE}
        for group, arrays, track in (("hands", HAND_ARRAYS, session.hands),
                                     ("head", HEAD_ARRAYS, session.head)):
            (tmp / group).mkdir()
            for key in arrays:
                rel = f"{group}/{key}.npy"
                if prewritten and rel in prewritten:
                    shutil.move(prewritten[rel], tmp / rel)
                else:
                    np.save(tmp / rel, np.ascontiguousarray(getattr(track, key)),
                            allow_pickle=False)
                files[f"{group}_{key}"] = {"path": rel}
        for entry in files.values():
            entry["sha256"] = sha256_file(tmp / entry["path"])
        for rel, data in (extra_files or {}).items():
            target = tmp / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        (tmp / MANIFEST).write_text(dumps_toml(manifest_to_dict(session.manifest, files)))
    return out


def _load_npy(path: Path, mmap: bool) -> np.ndarray:
    try:
        arr: np.ndarray = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
        return arr
    except FileNotFoundError:
        raise SessionError(f"{path}: file is missing") from None
    except (ValueError, OSError, EOFError) as err:
        raise SessionError(f"{path}: not a readable .npy array ({err})") from None


def load_mesh(path: Path) -> SpatialMesh:
    """The spatial mesh of a session (hgcli's PLY layout, else any PLY trimesh reads)."""
    try:
        own = read_hgcli_ply(path)
    except FileNotFoundError:
        raise SessionError(f"{path}: file is missing") from None
    except ValueError as err:
        raise SessionError(f"{path}: corrupt PLY: {err}") from None
    if own is None:
        import trimesh

        try:
            tm = trimesh.load(str(path), force="mesh", process=False)
        except Exception as err:  # trimesh raises many types on bad files
            raise SessionError(f"{path}: cannot read the mesh: {err}") from None
        own = (np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64))
    verts, faces = own
    if len(faces) == 0:
        raise SessionError(f"{path}: the spatial mesh has no triangles")
    if not np.all(np.isfinite(verts)):
        raise SessionError(f"{path}: the spatial mesh has non-finite vertices")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise SessionError(f"{path}: a face refers to a vertex that does not exist")
    return SpatialMesh(verts, faces)


def require_session(session_dir: Path | str) -> Path:
    """``session_dir`` as a Path when it is a folder holding a manifest; else the one
    line every command gives for a session that is not there."""
    d = Path(session_dir)
    hint = "give a folder made by 'hgcli ingest' or 'hgcli simulate'"
    if not d.is_dir():
        raise SessionError(f"no such session: {d}", hint=hint)
    if not (d / MANIFEST).is_file():
        raise SessionError(f"not a session: {d} (it has no {MANIFEST})", hint=hint)
    return d


def load_manifest(session_dir: Path | str) -> Manifest:
    """Only the manifest of a session (fast: reads no data file)."""
    d = require_session(session_dir)
    return manifest_from_dict(read_toml(d / MANIFEST, "the session manifest"), d)


# The last session loaded memory-mapped and verified, by folder, with the stamps of its
# manifest and files: the stages of one ``hgcli run`` share it instead of loading it again.
_last_loaded: dict[str, tuple[tuple[Stamp, ...], Session]] = {}


def load_session(session_dir: Path | str, *, verify: bool = True, mmap: bool = True) -> Session:
    """Load and validate a session directory.

    With ``verify`` every file's SHA-256 is checked against the manifest (once per file and
    stat stamp: :mod:`hgcli.session.verify`). With ``mmap`` the track arrays are
    memory-mapped rather than read into memory; such a session is kept, and returned again
    while none of its files changed.
    """
    d = Path(session_dir)
    manifest = load_manifest(d)
    data = read_toml(d / MANIFEST, "the session manifest")
    files = data.get("files", {})
    if not isinstance(files, dict):
        raise SessionError(f"{d}: {MANIFEST} [files] is malformed")
    required = {"spatial_mesh"} | {f"hands_{k}" for k in HAND_ARRAYS} | {
        f"head_{k}" for k in HEAD_ARRAYS}
    missing = sorted(required - set(files))
    if missing:
        raise SessionError(f"{d}: {MANIFEST} [files] lacks {', '.join(missing)}")
    paths: dict[str, Path] = {}
    for role in sorted(required):
        entry = files[role]
        if not isinstance(entry, dict):
            raise SessionError(f"{d}: {MANIFEST} [files] {role} is malformed")
        path = paths[role] = inside(d, str(entry.get("path", "")),
                                    f"{d / MANIFEST} [files] {role}", error=SessionError)
        if not path.is_file():
            raise SessionError(f"{path}: file is missing (listed in {MANIFEST} as {role})")
    if verify:
        verify_files(d, {str(files[r]["path"]): str(files[r].get("sha256")) for r in
                         sorted(required)}, hint="re-create the session with ingest or simulate")
    key = str(d.resolve())
    stamps = tuple(stamp_of(paths[r]) for r in sorted(required))
    stamps = (stamp_of(d / MANIFEST), *stamps)
    kept = _last_loaded.get(key)
    if mmap and kept is not None and kept[0] == stamps and stamps_enabled():
        return kept[1]
    mesh = load_mesh(paths["spatial_mesh"])
    hands = HandTrack(**{k: _load_npy(paths[f"hands_{k}"], mmap) for k in HAND_ARRAYS})
    head = HeadTrack(**{k: _load_npy(paths[f"head_{k}"], mmap) for k in HEAD_ARRAYS})
    validate_tracks(hands, head, d)
    session = Session(manifest=manifest, mesh=mesh, hands=hands, head=head)
    if mmap and verify:
        _last_loaded.clear()
        _last_loaded[key] = (stamps, session)
    return session
