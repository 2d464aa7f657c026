"""rosbag2 folders and MCAP files against what Humble and Jazzy read (no ROS 2 here).

The layouts are those of rosbag2's own readers: Humble's rosbag2_storage metadata_io.cpp
and rosbag2_transport qos.cpp, Jazzy's rosbag2_storage yaml.hpp and its mcap plugin
(mcap_storage.cpp): each field they read, for the version written, with its type.
"""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path
from typing import Any

import pytest
from ruamel.yaml import YAML

from hgcli.io.export import export_session
from tests.io.readback import read_mcap, read_rosbags
from tests.io.scenario import make_session

START = 1_765_700_000_000_000_000
TIME = {"nanoseconds_since_epoch": int}
DURATION = {"nanoseconds": int}
FILE = {"path": str, "starting_time": TIME, "duration": DURATION, "message_count": int}
# Humble (metadata_io.cpp decode): the fields it reads for any version >= 5.
HUMBLE = {"version": int, "storage_identifier": str, "duration": DURATION,
          "starting_time": TIME, "message_count": int, "relative_file_paths": [str],
          "compression_format": str, "compression_mode": str, "files": [FILE],
          "topics_with_message_count": [{"message_count": int, "topic_metadata": {
              "name": str, "type": str, "serialization_format": str,
              "offered_qos_profiles": str}}]}
# Jazzy (yaml.hpp decode) adds these for version 8; below 9 the QoS stay one string.
JAZZY_EXTRA = {"custom_data": (dict, type(None)), "ros_distro": str}
JAZZY_TOPIC_EXTRA = {"type_description_hash": str}
# Humble's qos.cpp (and Jazzy's for version < 9): each profile's keys, enums as integers.
RMW_TIME = {"sec": int, "nsec": int}
QOS = {"history": int, "depth": int, "reliability": int, "durability": int,
       "deadline": RMW_TIME, "lifespan": RMW_TIME, "liveliness": int,
       "liveliness_lease_duration": RMW_TIME, "avoid_ros_namespace_conventions": bool}


def conforms(value: Any, layout: Any, where: str = "") -> list[str]:
    """Where ``value`` lacks a field of ``layout`` or has it of another type."""
    if isinstance(layout, dict):
        if not isinstance(value, dict):
            return [f"{where}: not a mapping"]
        out = []
        for key, sub in layout.items():
            if key not in value:
                out.append(f"{where}.{key}: missing")
            else:
                out += conforms(value[key], sub, f"{where}.{key}")
        return out
    if isinstance(layout, list):
        if not isinstance(value, list):
            return [f"{where}: not a sequence"]
        return [e for i, v in enumerate(value) for e in conforms(v, layout[0], f"{where}[{i}]")]
    if isinstance(value, bool) and layout is int:
        return [f"{where}: a bool where an integer belongs"]
    return [] if isinstance(value, layout) else [f"{where}: {type(value).__name__}"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("rosbag2")
    d = make_session(root)
    out = {}
    for storage in ("mcap", "sqlite3"):
        out[storage] = export_session(d, ["rosbag2"], start_ns=START, storage=storage,
                                      out=root / f"bag_{storage}").results[0]
    out["mcap_file"] = export_session(d, ["mcap"], start_ns=START).results[0]
    out["kuka"] = export_session(d, ["rosbag2"], start_ns=START, target="ros2-kuka-drivers",
                                 out=root / "bag_kuka").results[0]
    return out


def _info(folder: Path) -> dict[str, Any]:
    data = YAML(typ="safe").load((folder / "metadata.yaml").read_text())
    return data["rosbag2_bagfile_information"]  # type: ignore[no-any-return]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_reads_in_humble_and_jazzy(bags: dict[str, Any], storage: str) -> None:
    res = bags[storage]
    info = _info(res.path)
    assert info["version"] == 8
    assert conforms(info, HUMBLE) == []
    assert conforms(info, JAZZY_EXTRA) == []
    for i, topic in enumerate(info["topics_with_message_count"]):
        meta = topic["topic_metadata"]
        assert conforms(meta, JAZZY_TOPIC_EXTRA, f"topic {i}") == []
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", meta["type_description_hash"])
        profiles = YAML(typ="safe").load(meta["offered_qos_profiles"])
        assert isinstance(profiles, list) and len(profiles) == 1
        assert conforms(profiles[0], QOS) == []
        assert profiles[0]["durability"] == (1 if meta["name"] in (
            "/robot_description", "/tf_static", "/spatial_mesh/points") else 2)
    assert info["storage_identifier"] == storage
    assert info["ros_distro"] == "jazzy"  # the ros2-jtc target's distro
    (name,) = info["relative_file_paths"]
    assert (res.path / name).is_file() and name.endswith(".mcap" if storage == "mcap"
                                                       else ".db3")
    # the counts and times are the bag's, as an independent reader finds them
    msgs, _ = read_rosbags(res.path)
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"]} == {t: len(m) for t, m in msgs.items()}
    first = min(t for m in msgs.values() for t, _ in m)
    last = max(t for m in msgs.values() for t, _ in m)
    assert info["starting_time"]["nanoseconds_since_epoch"] == first == START
    assert info["duration"]["nanoseconds"] == last - first
    assert info["message_count"] == sum(len(m) for m in msgs.values())
    assert info["files"][0]["message_count"] == info["message_count"]


def test_distro_follows_the_target(bags: dict[str, Any]) -> None:
    assert _info(bags["kuka"].path)["ros_distro"] == "humble"


def test_sqlite_metadata_row_is_the_yaml(bags: dict[str, Any]) -> None:
    """Jazzy's sqlite3 plugin reads the bag's metadata from the db's metadata table."""
    res = bags["sqlite3"]
    info = _info(res.path)
    db = res.path / info["relative_file_paths"][0]
    with sqlite3.connect(db) as conn:
        (version, text), = conn.execute("SELECT metadata_version, metadata FROM metadata")
    assert version == 8
    assert YAML(typ="safe").load(text) == info


@pytest.mark.parametrize("which", ["mcap", "mcap_file"])
def test_mcap_channels_and_rosbag2_record(bags: dict[str, Any], which: str) -> None:
    """Each channel: its QoS and type hash (what Jazzy's mcap plugin reads); a ``rosbag2``
    metadata record: ROS_DISTRO (Humble) and the serialized metadata (Jazzy)."""
    from mcap.reader import make_reader

    res = bags[which]
    path = (res.path / _info(res.path)["relative_file_paths"][0] if which == "mcap"
            else res.path)
    _, channels = read_mcap(path)
    for _, channel in channels.values():
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", channel.metadata["topic_type_hash"])
        assert "durability:" in channel.metadata["offered_qos_profiles"]
    # a known answer: the hash ROS 2 (Iron on) generates for std_msgs/msg/String
    assert channels["/robot_description"][1].metadata["topic_type_hash"] == (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    with path.open("rb") as fh:
        records = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    record = records["rosbag2"]
    assert record["ROS_DISTRO"] == "jazzy"
    info = YAML(typ="safe").load(record["serialized_metadata"])
    assert conforms(info, HUMBLE) == [] and conforms(info, JAZZY_EXTRA) == []
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes == {c.topic: c.metadata["topic_type_hash"] for _, c in channels.values()}
    if which == "mcap":
        assert info == _info(res.path)
