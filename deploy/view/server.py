"""The Rerun viewer server of a view: the `rerun` CLI of the [view] extra, gRPC and web viewer bound to 127.0.0.1.

`rr.serve_grpc()` and `rr.serve_web_viewer()` bind 0.0.0.0 (rerun-sdk 0.46.1); `rerun --serve-web --bind 127.0.0.1`
binds both servers to loopback. Analytics are off through `rerun analytics disable` run with a HOME of the view's
own (a folder in the run's logs/), so the user's own Rerun settings are neither read nor changed.
"""

from __future__ import annotations

import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from deploy.run.processes import term_with_parent
from deploy.user_errors import UsageError


def rerun_cli() -> Path:
    """The `rerun` binary of the rerun-sdk wheel (package rerun_cli, found without importing it); UsageError without
    the [view] extra. Not the `rerun` console script: that is a Python process whose binary child would outlive
    a terminate()."""
    import importlib.util
    spec = importlib.util.find_spec("rerun_cli")
    path = Path(spec.origin).parent / "rerun" if spec is not None and spec.origin else None
    if path is None or not path.exists():
        raise UsageError("the view needs the [view] extra: pip install -e '.[view]' (rerun-sdk)")
    return path


def private_home_env(home: Path) -> dict[str, str]:
    """The environment of a view's processes: HOME and the XDG folders inside `home`, analytics disabled there."""
    home.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"),
               XDG_DATA_HOME=str(home / ".local" / "share"), XDG_CACHE_HOME=str(home / ".cache"))
    subprocess.run([str(rerun_cli()), "analytics", "disable"], env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, timeout=30, check=True)
    return env


def viewer_url(web_port: int, grpc_port: int) -> str:
    """The web viewer's page with the stream in it; hide_welcome_screen keeps the page from fetching fonts and the
    examples manifest from the internet."""
    stream = quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
    return f"http://127.0.0.1:{web_port}/?url={stream}&hide_welcome_screen"


def grpc_url(grpc_port: int) -> str:
    return f"rerun+http://127.0.0.1:{grpc_port}/proxy"


@dataclass
class ViewerServer:
    """A running `rerun --serve-web` on loopback; `close()` ends it (SIGTERM, then SIGKILL)."""

    popen: subprocess.Popen
    web_port: int
    grpc_port: int

    @property
    def url(self) -> str:
        return viewer_url(self.web_port, self.grpc_port)

    @classmethod
    def start(cls, web_port: int, grpc_port: int, env: dict[str, str], log_path: Path,
              memory_limit: str = "25%", recordings: tuple[Path, ...] = ()) -> "ViewerServer":
        """The server on loopback, already holding `recordings` (.rrd files) when given."""
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "ab") as log:
            popen = subprocess.Popen(
                [str(rerun_cli()), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                 "--web-viewer-port", str(web_port), "--server-memory-limit", memory_limit, "--threads", "1",
                 *map(str, recordings)],
                env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                preexec_fn=term_with_parent)
        return cls(popen, web_port, grpc_port)

    def wait_listening(self, timeout_s: float = 30.0) -> bool:
        """True once both ports accept connections; False if the server exits or `timeout_s` passes."""
        import socket
        deadline = time.monotonic() + timeout_s
        pending = [self.grpc_port, self.web_port]
        while pending and self.popen.poll() is None and time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", pending[0]), timeout=1.0):
                    pending.pop(0)
            except OSError:
                time.sleep(0.05)  # poll interval of this bounded wait
        return not pending

    def close(self) -> None:
        if self.popen.poll() is None:
            self.popen.terminate()
            try:
                self.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout=5)
