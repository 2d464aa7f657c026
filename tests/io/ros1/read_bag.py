"""Run by Debian's /usr/bin/python3: ROS 1's own rosbag.Bag reads every message of a bag.

Prints JSON: per topic the message count, the type and md5 ROS 1 reports, and the values
the test compares (joint names and positions, trajectory joint names, header stamps); and
per type whether the bag's message definition is the installed one once comments,
spacing and package prefixes of field types are set aside.
"""

import json
import re
import sys

import rosbag
import roslib.message


def canonical(text):
    out = []
    for raw in text.splitlines():
        line = re.sub(r" ?= ?", "=", re.sub(r"\s+", " ", raw.split("#", 1)[0]).strip())
        if line and not line.startswith(("MSG:", "=")):
            line = re.sub(r"^\w+/", "", line)
        if line:
            out.append(line)
    return out


def definitions_match(bag):
    return {c.datatype: canonical(c.msg_def) == canonical(
        roslib.message.get_message_class(c.datatype)._full_text)
        for c in bag._connections.values()}


def main(path):
    out = {}
    with rosbag.Bag(path) as bag:
        out["definitions_match"] = definitions_match(bag)
        for topic, msg, t in bag.read_messages():
            rec = out.setdefault(topic, {"count": 0, "type": msg._type, "md5": msg._md5sum,
                                         "log_ns": [], "stamp_ns": [], "names": None,
                                         "positions": []})
            rec["count"] += 1
            rec["log_ns"].append(t.to_nsec())
            header = getattr(msg, "header", None)
            if header is not None:
                rec["stamp_ns"].append(header.stamp.to_nsec())
            if msg._type == "sensor_msgs/JointState":
                rec["names"] = list(msg.name)
                rec["positions"].append(list(msg.position))
            elif msg._type == "trajectory_msgs/JointTrajectory":
                rec["names"] = list(msg.joint_names)
                rec["positions"].append(list(msg.points[0].positions))
            elif topic == "/tf_static":
                rec["names"] = sorted(f"{tr.header.frame_id}>{tr.child_frame_id}"
                                      for tr in msg.transforms)
            elif topic == "/robot_description":
                rec["names"] = [msg.data]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
