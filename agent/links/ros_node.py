"""The process's one ROS 1 node (rospy allows one per process), made on 127.0.0.1 with the run's master."""

from __future__ import annotations

import os

import rospy

LOOPBACK = "127.0.0.1"
_node: str | None = None


def ros_node(name: str, master_uri: str) -> str:
    """Start this process's node `name` on `master_uri` (http://127.0.0.1:PORT/) the first time; later calls keep the
    first node (a process has one) and return its name. ROS_IP and ROS_HOSTNAME are loopback: nothing listens
    elsewhere. rospy's signal handlers stay off (the process's own shut it down)."""
    global _node
    if _node is None and rospy.core.is_initialized():  # a node made elsewhere in this process (a test's world)
        _node = rospy.get_name()
    if _node is None:
        if not master_uri:
            raise ValueError("ros: no master URI (scenario [ros] master, or ROS_MASTER_URI)")
        os.environ["ROS_MASTER_URI"] = master_uri
        os.environ["ROS_IP"] = os.environ["ROS_HOSTNAME"] = LOOPBACK
        rospy.init_node(name, anonymous=False, disable_signals=True, disable_rosout=True)
        _node = rospy.get_name()
    return _node
