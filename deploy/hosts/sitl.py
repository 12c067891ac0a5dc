"""ArduCopter SITL instances (ArduPilot's own firmware, built locally): find the binary and its defaults, start, reap.

The binary's path comes from ZENFLOCK_ARDUCOPTER; its defaults file from ZENFLOCK_ARDUCOPTER_DEFAULTS, or else from the
ArduPilot tree the binary was built in (Tools/autotest/default_params/copter.parm in one of its parent folders, e.g.
<tree>/build/sitl/bin/arducopter). Each instance runs in its own working directory (its eeprom.bin, logs) with
`-I N`: its SERIAL0 is a TCP server on 5760 + 10*N that starts the simulation once a client connects. SITL binds that
port on every interface; the project connects to it on 127.0.0.1 only.
"""

from __future__ import annotations

import os
import socket
import subprocess
from dataclasses import dataclass
from pathlib import Path

from deploy.hosts.firmware_process import STOP_TIMEOUT_S, log_tail, start_logged, stop_group

ARDUCOPTER_ENV = "ZENFLOCK_ARDUCOPTER"
DEFAULTS_ENV = "ZENFLOCK_ARDUCOPTER_DEFAULTS"
DEFAULTS_IN_TREE = Path("Tools/autotest/default_params/copter.parm")
SERIAL0_BASE_PORT = 5760
PORTS_PER_INSTANCE = 10
MAX_INSTANCE = 50


def arducopter_binary() -> Path | None:
    """The ArduCopter SITL binary ZENFLOCK_ARDUCOPTER names, None when unset; ValueError if it is not a program."""
    value = os.environ.get(ARDUCOPTER_ENV, "")
    if not value:
        return None
    path = Path(value)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise ValueError(f"{ARDUCOPTER_ENV} must name the arducopter SITL program: got {value!r}")
    return path


def copter_defaults(binary: Path) -> Path:
    """ZENFLOCK_ARDUCOPTER_DEFAULTS, else copter.parm of the ArduPilot tree above the binary."""
    value = os.environ.get(DEFAULTS_ENV, "")
    if value:
        if not Path(value).is_file():
            raise ValueError(f"{DEFAULTS_ENV} must name a parameter file: got {value!r}")
        return Path(value)
    for folder in Path(binary).resolve().parents:
        if (folder / DEFAULTS_IN_TREE).is_file():
            return folder / DEFAULTS_IN_TREE
    raise ValueError(f"no {DEFAULTS_IN_TREE} above {binary}: set {DEFAULTS_ENV} to ArduCopter's defaults file")


def serial0_port(instance: int) -> int:
    return SERIAL0_BASE_PORT + PORTS_PER_INSTANCE * instance


def free_instance(first: int = 0) -> int:
    """The first instance number from `first` whose SERIAL0..2 ports (+0, +2, +3) nobody holds."""
    for instance in range(first, MAX_INSTANCE):
        base = serial0_port(instance)
        if all(_port_free(base + k) for k in (0, 2, 3)):
            return instance
    raise RuntimeError(f"no free SITL instance in {first}..{MAX_INSTANCE - 1}")


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


@dataclass
class SitlInstance:
    """One running arducopter process; `url` is the adapter's pymavlink URL for its SERIAL0."""

    process: subprocess.Popen
    instance: int
    workdir: Path

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{serial0_port(self.instance)}"

    @classmethod
    def start(cls, binary: Path, workdir: Path, *, instance: int, system_id: int | None = None,
              home: tuple[float, float, float, float] | None = None, speedup: float = 1.0,
              serials: tuple[str, ...] = ()) -> "SitlInstance":
        """`arducopter --model + --speedup S --defaults copter.parm -I N [--sysid ID] [--home lat,lon,alt,yaw]
        [--serial0 A --serial1 B ...]` (`serials`: SITL's device strings, e.g. ("none", "tcp:2"): SERIAL0 off, SERIAL1
        a TCP server on 5762 + 10 N)."""
        workdir.mkdir(parents=True, exist_ok=True)
        command = [str(binary), "--model", "+", "--speedup", f"{speedup:g}", "--defaults", str(copter_defaults(binary)),
                   "-I", str(instance)]
        if system_id is not None:
            command += ["--sysid", str(system_id)]
        if home is not None:
            command += ["--home", ",".join(f"{v:.8g}" for v in home)]
        for k, device in enumerate(serials):
            command += [f"--serial{k}", device]
        return cls(start_logged(command, workdir, "arducopter.log"), instance, workdir)

    def log_tail(self, chars: int = 2000) -> str:
        return log_tail(self.workdir / "arducopter.log", chars)

    def flight_logs(self) -> list[Path]:
        """ArduPilot's own flight logs of this instance (DataFlash, `logs/*.BIN` in its working folder)."""
        return sorted((self.workdir / "logs").glob("*.BIN"))

    def stop(self) -> int:
        """SIGTERM, then SIGKILL after STOP_TIMEOUT_S; the exit code."""
        return stop_group(self.process, STOP_TIMEOUT_S)
