"""Write streams as one MCAP file with ROS 2 CDR messages (Foxglove, ``ros2 bag play``).

Schemas are ``ros2msg`` text from the rosbags typestore (what mcap-ros2-support decodes);
each channel carries its offered QoS (latched topics transient local) and its type's RIHS01
hash (``topic_type_hash``) in its metadata, and a ``rosbag2`` metadata record names the
distro and holds the bag's metadata, as rosbag2's own mcap plugin writes them (Humble reads
``ROS_DISTRO``, Jazzy ``serialized_metadata``).
The canonical session itself rides along as attachments (``hgcli-session/<relative path>``:
``session.toml``, the mesh, the track arrays, the ground truth when present) with an
``hgcli`` metadata record, so ``hgcli ingest`` can rebuild the session from the MCAP alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.atomic import atomic_path
from hgcli.io.bag_metadata import bag_metadata, dump_yaml
from hgcli.io.messages import MessageFactory, Stream, time_order
from hgcli.io.qos import offered_qos_yaml

#: Attachment names of the embedded session start with this, then the relative path.
SESSION_PREFIX = "hgcli-session/"
#: The name of the metadata record describing the embedded session.
METADATA_NAME = "hgcli"


def session_attachments(session_dir: Path | str) -> list[tuple[str, bytes]]:
    """The canonical session's files as (relative path, bytes), manifest first.

    The manifest's ``[files]`` (mesh and track arrays, with their SHA-256), then the
    ground truth (``ground_truth.toml`` and ``ground_truth/*.npy``) when the session has one;
    the stage outputs (registration, trajectory, exports) are not part of the session.
    """
    import tomllib

    from hgcli.containment import inside
    from hgcli.errors import ExportError

    d = Path(session_dir)

    def read(rel: str) -> tuple[str, bytes]:
        # A link out of the session (ground_truth/x.npy -> /etc/passwd) is refused, not
        # embedded: an export carries the session and nothing else.
        return rel, inside(d, rel, f"{d}: cannot export", error=ExportError).read_bytes()

    out = [read("session.toml")]
    files = tomllib.loads(out[0][1].decode()).get("files", {})
    out += [read(str(e["path"])) for e in files.values()]
    if (d / "ground_truth.toml").is_file():
        out.append(read("ground_truth.toml"))
        out += [read(f"ground_truth/{p.name}")
                for p in sorted((d / "ground_truth").glob("*.npy"))]
    return out


def write_mcap(streams: Sequence[Stream], target: Path | str, *,
               attachments: Sequence[tuple[str, bytes]] = (),
               metadata: Mapping[str, str] | None = None, distro: str = "jazzy",
               bag_info: Mapping[str, Any] | None = None) -> Path:
    """Write ``streams`` (ROS 2 serialized) to ``target`` atomically; returns the path.

    ``attachments`` (relative path, bytes) are stored as ``hgcli-session/<path>``
    attachments and ``metadata`` as the ``hgcli`` metadata record (see
    :func:`session_attachments`). ``bag_info`` is the rosbag2 metadata the ``rosbag2``
    record holds (default: that of a bag of this one file).
    """
    from mcap.writer import CompressionType, Writer

    target = Path(target)
    factory = MessageFactory(2)
    info = bag_info if bag_info is not None else bag_metadata(streams, "mcap", target.name,
                                                              distro)
    with atomic_path(target) as tmp, tmp.open("wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, chunk_size=4 << 20)
        writer.start(profile="ros2", library="hgcli")
        schemas: dict[str, int] = {}
        channels = []
        for s in streams:
            if s.msgtype not in schemas:
                text, _ = factory.msgdef(s.msgtype)
                schemas[s.msgtype] = writer.register_schema(name=s.msgtype, encoding="ros2msg",
                                                            data=text.encode())
            meta = {"offered_qos_profiles": offered_qos_yaml(s.latched),
                    "topic_type_hash": factory.msgdef(s.msgtype)[1]}
            channels.append(writer.register_channel(topic=s.topic, message_encoding="cdr",
                                                    schema_id=schemas[s.msgtype],
                                                    metadata=meta))
        if streams:  # an MCAP of attachments alone is valid too
            which, index, times = time_order(streams)
            seq = np.zeros(len(streams), np.int64)
            add = writer.add_message
            for w, i, t in zip(which.tolist(), index.tolist(), times.tolist(), strict=True):
                seq[w] += 1
                add(channels[w], log_time=t, data=streams[w].payloads[i], publish_time=t,
                    sequence=int(seq[w]))
        for rel, data in attachments:
            media = "application/toml" if rel.endswith(".toml") else "application/octet-stream"
            writer.add_attachment(create_time=0, log_time=0, name=SESSION_PREFIX + rel,
                                  media_type=media, data=data)
        writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(dict(info)),
                                        "ROS_DISTRO": distro})
        if metadata is not None:
            writer.add_metadata(METADATA_NAME, dict(metadata))
        writer.finish()
    return target

