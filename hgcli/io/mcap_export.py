"""Write streams as one MCAP file with ROS 2 CDR messages (Foxglove, ``ros2 bag play``).

Schemas are ``ros2msg`` text from the rosbags typestore (what mcap-ros2-support decodes);
latched topics carry their transient-local QoS in the channel metadata, as rosbag2 does.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hgcli.io.atomic import atomic_path
from hgcli.io.messages import MessageFactory, Stream, time_order
from hgcli.io.qos import offered_qos_yaml


def write_mcap(streams: Sequence[Stream], target: Path | str) -> Path:
    """Write ``streams`` (ROS 2 serialized) to ``target`` atomically; returns the path."""
    from mcap.writer import CompressionType, Writer

    target = Path(target)
    factory = MessageFactory(2)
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
            meta = {"offered_qos_profiles": offered_qos_yaml(s.latched)}
            channels.append(writer.register_channel(topic=s.topic, message_encoding="cdr",
                                                    schema_id=schemas[s.msgtype],
                                                    metadata=meta))
        which, index, times = time_order(streams)
        seq = np.zeros(len(streams), np.int64)
        add = writer.add_message
        for w, i, t in zip(which.tolist(), index.tolist(), times.tolist(), strict=True):
            seq[w] += 1
            add(channels[w], log_time=t, data=streams[w].payloads[i], publish_time=t,
                sequence=int(seq[w]))
        writer.finish()
    return target

