"""Read exported bags back with the libraries' own readers, into plain per-topic records."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any


def read_rosbags(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """rosbags AnyReader (ROS 1 .bag or rosbag2 folder): messages and connections by topic."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            out[conn.topic].append((stamp, reader.deserialize(raw, conn.msgtype)))
    return dict(out), conns


def read_mcap(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """mcap reader with the ROS 2 decoder: messages and (schema name, channel) by topic."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    channels: dict[str, Any] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out[channel.topic].append((message.log_time, decoded))
            channels[channel.topic] = (schema.name, channel)
    return dict(out), channels
