"""ROS 2 QoS profiles offered by exported topics (stored in bag metadata)."""

from __future__ import annotations

from typing import Any


def offered_qos(latched: bool) -> list[Any]:
    """rosbags Qos profiles: reliable, keep-last; latched topics transient local, depth 1.

    Transient local is what ``/robot_description`` and ``/tf_static`` need, so a node that
    subscribes after the bag started playing still receives them.
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)  # 0 s deadline / lifespan / lease: the default, i.e. none
    return [Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else 100,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )]


def offered_qos_yaml(latched: bool) -> str:
    """The same profile as rosbag2 metadata YAML (what MCAP channel metadata holds)."""
    from rosbags.rosbag2.metadata import dump_qos_v8

    text: str = dump_qos_v8(offered_qos(latched))
    return text
