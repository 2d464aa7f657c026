"""Run by Debian's /usr/bin/python3: ROS 1's own rosbag.Bag reads every message of a bag.

Prints JSON: per topic the message count, the type and md5 ROS 1 reports, and the values
the test compares (joint names and positions, trajectory joint names, header stamps).
"""

import json
import sys

import rosbag


def main(path):
    out = {}
    with rosbag.Bag(path) as bag:
        for topic, msg, t in bag.read_messages():
            rec = out.setdefault(topic, {"count": 0, "type": msg._type, "md5": msg._md5sum,
                                         "log_ns": [], "stamp_ns": [], "names": None,
                                         "positions": []})
            rec["count"] += 1
            rec["log_ns"].append(t.to_nsec())
            header = getattr(msg, "header", None)
            if header is not None:
                rec["stamp_ns"].append(header.stamp.to_nsec())
            if topic == "/joint_states":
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
