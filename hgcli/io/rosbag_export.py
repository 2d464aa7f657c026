"""Write streams as a ROS 2 bag (sqlite3 or mcap storage) or a ROS 1 ``.bag``, with rosbags.

Both writers refuse an existing path, so each bag is written beside its target under a
temporary name and renamed into place at the end; on any error the temporary is removed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

from hgcli.errors import ExportError
from hgcli.io.atomic import replace_dir
from hgcli.io.messages import MessageFactory, Stream, time_order
from hgcli.io.qos import offered_qos

Storage = Literal["sqlite3", "mcap"]


def _fail(target: Path, err: BaseException) -> ExportError:
    reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
    return ExportError(f"cannot write {target}: {reason}",
                       hint="check that the folder exists, is writable and has free space")


@contextlib.contextmanager
def _staged(target: Path) -> Iterator[Path]:
    """Yield a path (not yet existing) in a temporary sibling folder; move it to ``target``."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp",
                                      dir=target.parent))
    except OSError as err:
        raise _fail(target, err) from None
    try:
        inner = stage / target.name
        yield inner
        if target.is_dir() and not target.is_symlink():
            replace_dir(inner, target)  # the old bag stays until the new one is in place
        else:
            os.replace(inner, target)
    except ExportError:
        raise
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


def write_rosbag2(streams: Sequence[Stream], target: Path | str,
                  storage: Storage = "sqlite3") -> Path:
    """A rosbag2 folder (metadata.yaml + .db3 or .mcap) of ROS 2 serialized ``streams``."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    target = Path(target)
    factory = MessageFactory(2)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with _staged(target) as path, Writer(path, version=8, storage_plugin=plugin) as writer:
        conns = [writer.add_connection(s.topic, s.msgtype, typestore=factory.ts,
                                       offered_qos_profiles=offered_qos(s.latched))
                 for s in streams]
        _write_sorted(writer.write, conns, streams)
    return target


def write_rosbag1(streams: Sequence[Stream], target: Path | str) -> Path:
    """A ROS 1 ``.bag`` of ROS 1 serialized ``streams`` (latched topics marked latching)."""
    from rosbags.rosbag1 import Writer

    target = Path(target)
    factory = MessageFactory(1)
    with _staged(target) as path:
        writer = Writer(path)
        writer.set_compression(Writer.CompressionFormat.LZ4)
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
