"""PX4 SITL instances with PX4's built-in SIH quadrotor (PX4's own firmware, built locally): find, start, reap.

The build folder comes from ZENFLOCK_PX4 (`<PX4 tree>/build/px4_sitl_default`, holding bin/px4 and etc/). Instance N
runs `bin/px4 -d -i N <build>/etc` with PX4_SYS_AUTOSTART=10040 (sihsim_quadx: no Gazebo) in its own working folder
(parameters, dataman, logs); its MAV_SYS_ID is N + 1. Its offboard MAVLink link listens on UDP 14580 + N and sends to
14540 + N on 127.0.0.1: the adapter listens there (`udpin:127.0.0.1:<14540 + N>`). PX4 keeps `px4-sock-N` and
`px4_lock-N` in the system temp folder: an instance number is free when no process holds its lock and its ports are
free; a stale lock (nobody holds it) is removed.
"""

from __future__ import annotations

import fcntl
import os
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from deploy.hosts.firmware_process import STOP_TIMEOUT_S, log_tail, start_logged, stop_group

PX4_ENV = "ZENFLOCK_PX4"
SIH_QUADX_AUTOSTART = "10040"
OFFBOARD_LOCAL_BASE_PORT = 14580  # PX4 listens here (+N)
OFFBOARD_REMOTE_BASE_PORT = 14540  # PX4 sends here (+N): the adapter's port
GCS_LOCAL_BASE_PORT = 18570  # PX4's ground-station link (+N), which sends to 14550
OTHER_LOCAL_BASE_PORTS = (14280, 13030, 19450)  # its payload, gimbal and SIH display links (+N)
MAX_INSTANCE = 10  # PX4's rc sends every instance above 9 to one offboard port (14549): 0..9 only


def px4_build_dir() -> Path | None:
    """The PX4 SITL build folder ZENFLOCK_PX4 names, None when unset; ValueError if it holds no bin/px4 and etc/."""
    value = os.environ.get(PX4_ENV, "")
    if not value:
        return None
    path = Path(value)
    why = build_dir_problem(path)
    if why:
        raise ValueError(f"{PX4_ENV} must name a PX4 SITL build folder (build/px4_sitl_default): {why}")
    return path


def build_dir_problem(path: Path) -> str:
    """"" for a usable PX4 SITL build folder, else what is wrong with it."""
    binary = path / "bin" / "px4"
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        return f"no executable {binary}"
    if not (path / "etc" / "init.d-posix" / "rcS").is_file():
        return f"no {path / 'etc/init.d-posix/rcS'}"
    return ""


def offboard_port(instance: int) -> int:
    """The UDP port PX4 instance N sends its offboard link to (the adapter listens on it)."""
    return OFFBOARD_REMOTE_BASE_PORT + instance


def _lock_path(instance: int) -> Path:
    return Path(tempfile.gettempdir()) / f"px4_lock-{instance}"


def _sock_path(instance: int) -> Path:
    return Path(tempfile.gettempdir()) / f"px4-sock-{instance}"


def _lock_held(instance: int) -> bool:
    """Whether a running PX4 holds instance N's lock file; a stale lock file and socket are removed."""
    path = _lock_path(instance)
    if not path.exists():
        try:
            _sock_path(instance).unlink()  # nobody runs instance N: a socket file left by a killed PX4
        except OSError:
            pass
        return False
    try:
        with open(path, "r+") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
    except OSError:
        return True  # someone else's file we cannot open: not ours to take
    for stale in (path, _sock_path(instance)):
        try:
            stale.unlink()
        except OSError:
            pass
    return False


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 0) -> int:
    """The first PX4 instance number from `first` whose lock nobody holds and whose UDP ports are free."""
    for instance in range(first, MAX_INSTANCE):
        ports = [base + instance for base in (OFFBOARD_LOCAL_BASE_PORT, OFFBOARD_REMOTE_BASE_PORT,
                                              GCS_LOCAL_BASE_PORT, *OTHER_LOCAL_BASE_PORTS)]
        if not _lock_held(instance) and all(_udp_free(p) for p in ports):
            return instance
    raise RuntimeError(f"no free PX4 SITL instance in {first}..{MAX_INSTANCE - 1}")


@dataclass
class Px4Instance:
    """One running PX4 SIH process; `url` is the adapter's pymavlink URL for its offboard link."""

    process: subprocess.Popen
    instance: int
    workdir: Path

    @property
    def url(self) -> str:
        return f"udpin:127.0.0.1:{offboard_port(self.instance)}"

    @property
    def system_id(self) -> int:
        return self.instance + 1

    @classmethod
    def start(cls, build_dir: Path, workdir: Path, *, instance: int,
              home: tuple[float, float, float] | None = None) -> "Px4Instance":
        """`bin/px4 -d -i N <build>/etc` with the SIH quadrotor, home at (lat deg, lon deg, alt m AMSL) if given."""
        workdir.mkdir(parents=True, exist_ok=True)
        build_dir = Path(build_dir).resolve()
        env = {**os.environ, "PX4_SYS_AUTOSTART": SIH_QUADX_AUTOSTART, "PX4_SIMULATOR": "sihsim",
               "PX4_SIM_MODEL": "sihsim_quadx"}
        if home is not None:
            env.update(PX4_HOME_LAT=f"{home[0]:.9f}", PX4_HOME_LON=f"{home[1]:.9f}", PX4_HOME_ALT=f"{home[2]:.3f}")
        command = [str(build_dir / "bin" / "px4"), "-d", "-i", str(instance), str(build_dir / "etc")]
        return cls(start_logged(command, workdir, "px4.log", env), instance, workdir)

    def log_tail(self, chars: int = 2000) -> str:
        return log_tail(self.workdir / "px4.log", chars)

    def flight_logs(self) -> list[Path]:
        """PX4's own flight logs of this instance (ULog, `log/<date>/*.ulg` in its working folder)."""
        return sorted((self.workdir / "log").glob("*/*.ulg"))

    def stop(self) -> int:
        """SIGTERM, then SIGKILL after STOP_TIMEOUT_S; the exit code. Its lock and socket files go with it."""
        code = stop_group(self.process, STOP_TIMEOUT_S)
        _lock_held(self.instance)  # removes the files a killed PX4 left
        return code
