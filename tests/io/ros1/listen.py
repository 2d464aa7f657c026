"""Run by Debian's /usr/bin/python3: a rospy node that records what `rosbag play` sends.

usage: listen.py TRAJECTORY_TOPIC EXPECTED_TRAJECTORIES OUT.json TIMEOUT_S
Subscribes to /robot_description, /tf_static and the trajectory topic, prints "ready" once
subscribed, and writes JSON when every expected message came (or at the timeout).
"""

import json
import sys
import threading
import time
from pathlib import Path

import rospy
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory


def main(topic, expected, out_path, timeout_s):
    got = {"robot_description": [], "tf_static": [], "trajectory": []}
    done = threading.Event()
    lock = threading.Lock()

    def check():
        if got["robot_description"] and got["tf_static"] and len(got["trajectory"]) >= expected:
            done.set()

    def on_description(msg):
        with lock:
            got["robot_description"].append(len(msg.data))
            check()

    def on_tf_static(msg):
        with lock:
            got["tf_static"].append(sorted(f"{tr.header.frame_id}>{tr.child_frame_id}"
                                           for tr in msg.transforms))
            check()

    def on_trajectory(msg):
        with lock:
            got["trajectory"].append({"names": list(msg.joint_names),
                                      "first": list(msg.points[0].positions),
                                      "points": len(msg.points)})
            check()

    rospy.init_node("hgcli_listener", anonymous=True, disable_signals=True)
    rospy.Subscriber("/robot_description", String, on_description)
    rospy.Subscriber("/tf_static", TFMessage, on_tf_static)
    rospy.Subscriber(topic, JointTrajectory, on_trajectory, queue_size=1000)
    print("ready", flush=True)
    t_end = time.monotonic() + timeout_s
    while not done.is_set() and time.monotonic() < t_end:
        done.wait(0.1)
    with lock, Path(out_path).open("w") as fh:
        json.dump(got, fh)
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4]))
