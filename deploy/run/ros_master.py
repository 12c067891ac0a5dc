"""[ros] master = "auto": Debian's rosmaster on a free 127.0.0.1 port for one run (stopped with the run's processes)."""

from __future__ import annotations

import shutil

from deploy.run.processes import ProcessGroup, free_tcp_port, until_listening
from deploy.user_errors import RunError

LOOPBACK = "127.0.0.1"
MASTER_READY_S = 30.0


def ros_env(master_uri: str) -> dict[str, str]:
    """What a ROS 1 process of the run needs: the master, and loopback as its own address (nothing listens elsewhere)."""
    return {"ROS_MASTER_URI": master_uri, "ROS_IP": LOOPBACK, "ROS_HOSTNAME": LOOPBACK}


async def start_master(procs: ProcessGroup) -> str:
    """Spawn `rosmaster --core` on a free loopback port and wait until it listens; its URI (http://127.0.0.1:PORT/).
    A RunError naming the fix when rosmaster is missing or does not come up."""
    program = shutil.which("rosmaster")
    if program is None:
        raise RunError("[ros] master = auto needs Debian's rosmaster: apt-get install python3-rosmaster "
                       "(make venv does), or set ros.master to an existing master's URI")
    port = free_tcp_port()
    uri = f"http://{LOOPBACK}:{port}/"
    child = procs.spawn_program("rosmaster", [program, "--core", "-p", str(port)], ros_env(uri))
    if not await until_listening(f"tcp/{LOOPBACK}:{port}", child.popen, MASTER_READY_S):
        raise RunError(f"rosmaster did not listen on {LOOPBACK}:{port} within {MASTER_READY_S:.0f} s "
                       f"(see {child.log_path})")
    return uri
