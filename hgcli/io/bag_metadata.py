"""rosbag2's bag metadata (``metadata.yaml``, and the copy mcap and sqlite3 storage keep).

Format version 8, which Humble and Jazzy both read: Humble takes any version and the
fields it knows (it writes version 5), Jazzy reads the QoS profiles of a version below 9 as
one YAML string. ``ros_distro`` names the distro the bag is for.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from hgcli.io.messages import MessageFactory, Stream
from hgcli.io.qos import offered_qos_yaml

METADATA_VERSION = 8


def bag_metadata(streams: Sequence[Stream], storage: Literal["mcap", "sqlite3"], file_name: str,
                 distro: str) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of a bag holding ``streams`` in one file."""
    factory = MessageFactory(2)
    starts = [int(s.t_ns.min()) for s in streams if len(s)]
    ends = [int(s.t_ns.max()) for s in streams if len(s)]
    start = min(starts, default=0)
    duration = max(ends, default=0) - start
    count = sum(len(s) for s in streams)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": storage,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": s.topic, "type": s.msgtype,
                                "serialization_format": "cdr",
                                "offered_qos_profiles": offered_qos_yaml(s.latched),
                                "type_description_hash": factory.msgdef(s.msgtype)[1]},
             "message_count": len(s)}
            for s in streams],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": None,
        "ros_distro": distro,
    }


def dump_yaml(data: Any) -> str:
    import io

    from ruamel.yaml import YAML

    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    out = io.StringIO()
    yaml.dump(data, out)
    return out.getvalue()
