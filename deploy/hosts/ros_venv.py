"""Debian's ROS 1 Python modules in the project's venv: a folder of links to only those modules, named by a .pth file.

Debian installs rospy, rosbag, the message packages and what they import for the system Python under
/usr/lib/python3/dist-packages. Putting that whole folder on the venv's path would let its numpy, yaml or pydantic
shadow (or be shadowed by) the venv's own; instead `python -m deploy.hosts.ros_venv` asks the system Python which
top-level modules the ROS imports load from there, links each one the venv cannot already import into
<venv>/ros-modules/, and writes <site-packages>/zenflock-ros.pth naming that folder (appended to sys.path, so the
venv's own packages always win).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import sysconfig
from pathlib import Path

SYSTEM_PYTHON = "/usr/bin/python3"
DIST_PACKAGES = "/usr/lib/python3/dist-packages"
# what the ROS link, the world's ROS bridge and the tests import (their dependencies come along)
ROS_IMPORTS = ("rospy", "rosgraph", "rosbag", "rostopic", "rosmaster", "std_msgs.msg", "geometry_msgs.msg",
               "nav_msgs.msg", "sensor_msgs.msg")
FOLDER_NAME = "ros-modules"
PTH_NAME = "zenflock-ros.pth"

_PROBE = """
import importlib, json, sys
for name in sys.argv[1].split(","):
    importlib.import_module(name)
tops = {}
for name, module in list(sys.modules.items()):
    path = getattr(module, "__file__", None) or ""
    if path.startswith(sys.argv[2] + "/") and "." not in name:
        tops[name] = path
print(json.dumps(tops))
"""


def system_ros_modules() -> dict[str, Path]:
    """Top-level module name -> its file or package folder under dist-packages, as the system Python loads them for
    ROS_IMPORTS; a RuntimeError naming what failed when the system Python cannot import them."""
    done = subprocess.run([SYSTEM_PYTHON, "-c", _PROBE, ",".join(ROS_IMPORTS), DIST_PACKAGES],
                          capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"{SYSTEM_PYTHON} cannot import the ROS modules: {last}")
    found = {}
    for name, path in json.loads(done.stdout).items():
        file = Path(path)
        found[name] = file.parent if file.name == "__init__.py" else file
    return found


def link_into_venv(modules: dict[str, Path], site_packages: Path, venv: Path) -> list[str]:
    """Link each module the venv cannot import itself into <venv>/ros-modules and name that folder in a .pth file;
    returns the names linked (a module the venv has, e.g. yaml or pyparsing, keeps the venv's version)."""
    folder = venv / FOLDER_NAME
    folder.mkdir(exist_ok=True)
    for old in folder.iterdir():
        if old.is_symlink():
            old.unlink()
    linked = []
    for name, path in sorted(modules.items()):
        if importlib.util.find_spec(name) is not None and not _from_folder(name, folder):
            continue
        (folder / path.name).symlink_to(path)
        # a C extension's package (roslz4 and its _roslz4) comes with its files as they are named there
        linked.append(name)
    (site_packages / PTH_NAME).write_text(f"{folder}\n")
    return linked


def _from_folder(name: str, folder: Path) -> bool:
    spec = importlib.util.find_spec(name)
    return spec is not None and spec.origin is not None and str(spec.origin).startswith(str(folder))


def main() -> int:
    try:
        modules = system_ros_modules()
    except (OSError, RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"warning: ROS 1 is not usable from the venv: {exc}", file=sys.stderr)
        return 1
    site_packages = Path(sysconfig.get_paths()["purelib"])
    linked = link_into_venv(modules, site_packages, Path(sys.prefix))
    print(f"ROS 1 modules linked into {Path(sys.prefix) / FOLDER_NAME}: {', '.join(linked)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
