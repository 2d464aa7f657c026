"""Write streams as a ROS 2 bag (mcap or sqlite3 storage) or a ROS 1 ``.bag``.

Both writers refuse an existing path, so each bag is written beside its target under a
temporary name and renamed into place at the end; on any error the temporary is removed.

ROS 1 bags are written by rosbags, with chunks compressed the way ROS 1's own roslz4
decodes them: LZ4 frames of independent blocks, with a content checksum and no stored
content size (roslz4 refuses any other frame), or bz2, or none.

A rosbag2 folder holds ``metadata.yaml`` (:mod:`hgcli.io.bag_metadata`) and one storage
file. The mcap storage file is written by :mod:`hgcli.io.mcap_export`, with the
``offered_qos_profiles`` and ``topic_type_hash`` channel metadata and the ``rosbag2``
metadata record rosbag2's own mcap plugin writes; the sqlite3 one by rosbags, its stored
metadata replaced by ours.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import sqlite3
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

from hgcli.atomic import replace_dir, write_hint
from hgcli.errors import ExportError, HgcliError
from hgcli.io.bag_metadata import METADATA_VERSION, bag_metadata, dump_yaml
from hgcli.io.messages import MessageFactory, Stream, time_order
from hgcli.io.qos import offered_qos

Storage = Literal["mcap", "sqlite3"]
STORAGES: tuple[Storage, ...] = ("mcap", "sqlite3")
Compression = Literal["lz4", "bz2", "none"]
COMPRESSIONS: tuple[Compression, ...] = ("lz4", "bz2", "none")


def _fail(target: Path, err: BaseException) -> ExportError:
    if isinstance(err, OSError):
        reason, code = err.strerror or str(err), err.errno
    else:
        # sqlite3 says "database or disk is full", or "disk I/O error" when a write is cut
        # short (a file size limit); either way the bag could not be written whole
        reason = f"sqlite3: {err}"
        code = errno.ENOSPC if isinstance(err, sqlite3.OperationalError) else None
    return ExportError(f"cannot write {target}: {reason}", hint=write_hint(code))


@contextlib.contextmanager
def _staged(target: Path) -> Iterator[Path]:
    """Yield a path (not yet existing) in a temporary sibling folder; move it to ``target``."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp",
                                      dir=target.parent))
    except OSError as err:
        raise _fail(target, err) from None
    inner = stage / target.name
    try:
        yield inner
        if target.is_dir() and not target.is_symlink():
            replace_dir(inner, target)  # the old bag stays until the new one is in place
        else:
            os.replace(inner, target)
    except ExportError:
        raise
    except HgcliError as err:
        # a writer's own atomic file inside the stage: name it where it was to go
        raise ExportError(err.message.replace(str(inner), str(target)),
                          hint=err.hint) from None
    except (OSError, sqlite3.Error) as err:  # a full disk reaches sqlite3 first
        raise _fail(target, err) from None
    except Exception as err:
        from rosbags.rosbag1 import WriterError as Writer1Error
        from rosbags.rosbag2 import WriterError as Writer2Error

        if isinstance(err, (Writer1Error, Writer2Error)):
            cause = err.__cause__ if isinstance(err.__cause__, OSError) else err
            raise _fail(target, cause) from None
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def write_rosbag2(streams: Sequence[Stream], target: Path | str, storage: Storage = "mcap",
                  distro: str = "jazzy") -> Path:
    """A rosbag2 folder (metadata.yaml + .mcap or .db3) of ROS 2 serialized ``streams``."""
    target = Path(target)
    with _staged(target) as path:
        path.mkdir()
        suffix = ".mcap" if storage == "mcap" else ".db3"
        name = f"{target.name}_0{suffix}"
        info = bag_metadata(streams, storage, name, distro)
        if storage == "mcap":
            from hgcli.io.mcap_export import write_mcap

            write_mcap(streams, path / name, distro=distro, bag_info=info)
        else:
            _write_sqlite3(streams, path, name, info)
        (path / "metadata.yaml").write_text(
            dump_yaml({"rosbag2_bagfile_information": info}), encoding="utf-8")
    return target


def _write_sqlite3(streams: Sequence[Stream], folder: Path, name: str,
                   info: dict[str, Any]) -> None:
    """The .db3 by rosbags (in a scratch folder: its writer makes the bag folder itself),
    with the metadata row it stores rewritten to ours."""
    import sqlite3

    from rosbags.rosbag2 import StoragePlugin, Writer

    factory = MessageFactory(2)
    scratch = folder / "rosbags"
    with Writer(scratch, version=METADATA_VERSION,
                storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = [writer.add_connection(s.topic, s.msgtype, typestore=factory.ts,
                                       offered_qos_profiles=offered_qos(s.latched))
                 for s in streams]
        _write_sorted(writer.write, conns, streams)
    db = folder / name
    os.replace(scratch / "rosbags.db3", db)
    shutil.rmtree(scratch)
    with contextlib.closing(sqlite3.connect(db)) as conn:
        conn.execute("UPDATE metadata SET metadata = ?", (dump_yaml(info).strip(),))
        conn.commit()


def roslz4_frame(data: bytes) -> bytes:
    """``data`` as one LZ4 frame roslz4 decodes: independent blocks, a content checksum,
    no content size (ros_comm's utilities/roslz4/src/lz4s.c refuses the other choices)."""
    import lz4.frame  # type: ignore[import-untyped]

    out: bytes = lz4.frame.compress(data, block_linked=False, content_checksum=True,
                                    store_size=False)
    return out


def write_rosbag1(streams: Sequence[Stream], target: Path | str,
                  compression: Compression = "lz4") -> Path:
    """A ROS 1 ``.bag`` of ROS 1 serialized ``streams`` (latched topics marked latching)."""
    from rosbags.rosbag1 import Writer

    target = Path(target)
    factory = MessageFactory(1)
    with _staged(target) as path:
        writer = Writer(path)
        if compression == "lz4":
            writer.set_compression(Writer.CompressionFormat.LZ4)
            writer.compressor = roslz4_frame
        elif compression == "bz2":
            writer.set_compression(Writer.CompressionFormat.BZ2)
        with writer:
            conns = [writer.add_connection(s.topic, s.msgtype, typestore=factory.ts,
                                           callerid="/hgcli",
                                           latching=1 if s.latched else None)
                     for s in streams]
            _write_sorted(writer.write, conns, streams)
    return target


def _write_sorted(write: Callable[[Any, int, bytes], None], conns: Sequence[Any],
                  streams: Sequence[Stream]) -> None:
    """Every message through ``write(connection, time, data)``, in time order."""
    which, index, times = time_order(streams)
    for w, i, t in zip(which.tolist(), index.tolist(), times.tolist(), strict=True):
        write(conns[w], t, streams[w].payloads[i])
