"""Run by Debian's /usr/bin/python3: load a URDF as /robot_description, start ROS 1's
robot_state_publisher on it and print, as JSON, the fixed frames it publishes on
/tf_static and the moving frames it publishes on /tf once /joint_states arrive.

usage: static_frames.py URDF JOINT_NAMES_COMMA_SEPARATED
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import rospy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

RSP = "/usr/lib/robot_state_publisher/robot_state_publisher"


def main(urdf, names):
    rospy.init_node("hgcli_rsp_probe", anonymous=True, disable_signals=True)
    rospy.set_param("/robot_description", Path(urdf).read_text())
    static, moving = set(), set()
    rospy.Subscriber("/tf_static", TFMessage, lambda m: static.update(
        f"{t.header.frame_id}>{t.child_frame_id}" for t in m.transforms))
    rospy.Subscriber("/tf", TFMessage, lambda m: moving.update(
        f"{t.header.frame_id}>{t.child_frame_id}" for t in m.transforms))
    pub = rospy.Publisher("/joint_states", JointState, queue_size=10)
    rsp = subprocess.Popen([RSP], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    try:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and (not static or not moving):
            msg = JointState(name=names.split(","), position=[0.1] * len(names.split(",")))
            msg.header.stamp = rospy.Time.now()
            pub.publish(msg)
            time.sleep(0.1)
            if rsp.poll() is not None:
                break
    finally:
        alive = rsp.poll() is None
        rsp.terminate()
        log = rsp.communicate(timeout=10)[0]
    json.dump({"static": sorted(static), "moving": sorted(moving), "alive": alive,
               "log": log[-3000:]}, sys.stdout)
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
