"""Debian's ROS 1 for the tests: whether it is there (the reason to skip if not), a rosmaster of the session's own,
and its tools (rostopic, rosbag) run with their own Python against a master."""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import subprocess

import pytest

from tests.reaping import terminate_and_reap

ROS_TOOLS = ("rosmaster", "rostopic", "rosbag")


def missing_ros() -> str:
    """Why the ROS tests cannot run here ("" when they can)."""
    missing = [tool for tool in ROS_TOOLS if shutil.which(tool) is None]
    if missing:
        return f"Debian's ROS 1 tools are missing ({', '.join(missing)}): make venv installs them"
    if importlib.util.find_spec("rospy") is None:
        return "rospy is not importable from the venv: make venv links it (python -m deploy.hosts.ros_venv)"
    return ""


requires_ros = pytest.mark.skipif(bool(missing_ros()), reason=missing_ros() or "ROS 1 is there")


def tool_env(master: str) -> dict[str, str]:
    """The environment of one of Debian's ROS tools: the master, loopback, and none of our venv's Python settings."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHON"))}
    env.update(ROS_MASTER_URI=master, ROS_IP="127.0.0.1", ROS_HOSTNAME="127.0.0.1", PYTHONUNBUFFERED="1")
    return env


def ros_tool(args: list[str], master: str, timeout_s: float) -> subprocess.CompletedProcess:
    """A tool that ends by itself (rostopic echo -n, rosbag record --duration, rosbag info), bounded in time."""
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout_s, env=tool_env(master))


@contextlib.contextmanager
def rostopic_pub(topic: str, kind: str, yaml_message: str, master: str, rate_hz: float = 20.0):
    """`rostopic pub -r RATE topic kind message` for the length of the block (terminated and reaped after)."""
    proc = subprocess.Popen(["rostopic", "pub", "-r", str(rate_hz), topic, kind, yaml_message],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=tool_env(master))
    try:
        yield proc
    finally:
        terminate_and_reap(proc, 10)
