"""The live 3-D view in a real browser: headless Debian Chromium (Playwright) opens the viewer of a live run and of
its replay, and finds the robots' marker colour in the rendered page (none on the viewer's page without a stream)."""

from __future__ import annotations

import io
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.deploy.conftest import ROOT, SCENARIOS

pytestmark = [pytest.mark.processes, pytest.mark.slow]

CHROMIUM = Path("/usr/bin/chromium")
# WebGPU in software (SwiftShader): first frame in ~5-10 s, where WebGL takes ~15-30 s. --use-angle=swiftshader and
# --disable-gpu-rasterization (the Debian launcher turns rasterization on) were needed here: without them the GPU
# process found no shared-image backing for the WebGPU swap chain and the viewer crashed at its first frame
WEBGPU_FLAGS = ["--enable-unsafe-webgpu", "--enable-features=Vulkan", "--use-vulkan=swiftshader",
                "--use-webgpu-adapter=swiftshader", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                "--disable-gpu-rasterization"]
ROBOT_RGB = (255, 0, 255)  # deploy/view/live_view.py's ROBOT_RGB (not imported: this module must load without rerun)
MIN_ROBOT_PIXELS = 30      # three robots' markers cover 70-100 pixels at 640x360 (small: faster in software)
PAGE_TIMEOUT_S = 60.0


def _why_skip() -> str | None:
    if not CHROMIUM.exists():
        return "Debian's chromium is not installed (`make test` installs it: apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
        import rerun  # noqa: F401
    except ImportError:
        return "the [view] extra is not installed (pip install -e '.[view]')"
    return None


if _why_skip():
    pytest.skip(_why_skip(), allow_module_level=True)


def robot_pixels(png: bytes) -> int:
    """How many pixels of a screenshot are the robots' marker colour (flat-shaded, so within a small tolerance)."""
    from PIL import Image
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    return int((np.abs(rgb - np.array(ROBOT_RGB)).sum(axis=-1) < 40).sum())


class Lines:
    """A child's stdout read on a thread, so a test can wait for one line with a bound."""

    def __init__(self, popen: subprocess.Popen) -> None:
        self.seen: list[str] = []
        self._queue: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, args=(popen.stdout,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._queue.put(line)
        self._queue.put(None)  # the child closed its output: no line will come

    def wait_for(self, prefix: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if line is None:
                break
            self.seen.append(line)
            if line.startswith(prefix):
                return line[len(prefix):].strip()
        raise AssertionError(f"no line starting {prefix!r} within {timeout_s:.0f} s; saw: {''.join(self.seen)[-2000:]}")


def _zenflock(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _stop(popen: subprocess.Popen, timeout_s: float = 30.0) -> int:
    if popen.poll() is None:
        popen.send_signal(signal.SIGINT)
        try:
            popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait(timeout=10)
    return popen.returncode


def _robots_in_page(page, url: str, shot: Path) -> int:
    """Open `url` and screenshot it until the robots' colour shows (bounded); the last screenshot is kept."""
    page.goto(url + "&renderer=webgpu")
    deadline, count = time.monotonic() + PAGE_TIMEOUT_S, 0
    while time.monotonic() < deadline:
        png = page.screenshot()
        count = robot_pixels(png)
        if count >= MIN_ROBOT_PIXELS:
            break
        page.wait_for_timeout(300)  # the software renderer draws 2-4 frames a second
    shot.write_bytes(png)
    return count


def _empty_viewer(page, url: str, shot: Path) -> int:
    """The same viewer page without the stream, once its app started: the colour count of an empty scene."""
    started = threading.Event()
    page.on("console", lambda m: started.set() if "App started" in m.text else None)
    page.goto(url.split("?")[0] + "?hide_welcome_screen&renderer=webgpu")
    deadline = time.monotonic() + PAGE_TIMEOUT_S
    while not started.is_set() and time.monotonic() < deadline:
        page.wait_for_timeout(200)
    assert started.is_set(), "the viewer app did not start in the browser"
    page.wait_for_timeout(1000)  # a few software frames
    png = page.screenshot()
    shot.write_bytes(png)
    return robot_pixels(png)


def _ports(url: str) -> set[int]:
    """The web viewer's and the gRPC server's ports in a viewer URL."""
    return {int(url.split(":")[2].split("/")[0]), int(url.split("%3A")[2].split("%2F")[0])}


def _listening(ports: set[int]) -> list:
    import psutil
    return [c for c in psutil.net_connections("inet") if c.status == "LISTEN" and c.laddr.port in ports]


def _until_closed(ports: set[int], timeout_s: float = 10.0) -> list:
    """What still listens on `ports` after up to timeout_s (the viewer server ends with the process that fed it)."""
    deadline = time.monotonic() + timeout_s
    while _listening(ports) and time.monotonic() < deadline:
        time.sleep(0.1)  # poll interval of this bounded wait
    return _listening(ports)


@pytest.fixture
def browser_page():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=WEBGPU_FLAGS)
        try:
            yield browser.new_page(viewport={"width": 640, "height": 360})
        finally:
            browser.close()


def test_a_live_run_and_its_replay_show_the_robots_in_headless_chromium(tmp_path, browser_page):
    from deploy.run.processes import free_tcp_port
    out = tmp_path / "run"
    run = _zenflock("run", str(SCENARIOS / "quad3.toml"), "--out", str(out), "--quiet", "--set", "duration_s=120",
                    "--set", "agents.per_process=3", "--view", "--view-port", str(free_tcp_port()))
    try:
        url = Lines(run).wait_for("view: ", 90.0)
        assert url.startswith("http://127.0.0.1:") and "url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in url, url
        assert "hide_welcome_screen" in url, url  # else the page fetches fonts and examples from the internet
        ports = _ports(url)
        listening = _listening(ports)
        assert {c.laddr.port for c in listening} == ports and {c.laddr.ip for c in listening} == {"127.0.0.1"}
        assert _empty_viewer(browser_page, url, tmp_path / "empty.png") == 0
        assert _robots_in_page(browser_page, url, tmp_path / "live.png") >= MIN_ROBOT_PIXELS
    finally:
        code = _stop(run)
    assert code == 130  # interrupted by the test: the run reaps its processes and keeps what it recorded
    assert _until_closed(ports) == []  # no viewer server outlives its run
    assert (out / "run.rrd").stat().st_size > 0 and (out / "log.mcap").exists()
    analytics = json.loads((out / "logs" / "rerun-home" / ".config" / "rerun" / "analytics.json").read_text())
    assert analytics["analytics_enabled"] is False

    (out / "run.rrd").unlink()
    view = _zenflock("view", str(out), "--for", "120")
    try:
        lines = Lines(view)
        url = lines.wait_for("view: ", 60.0)
        ports = _ports(url)
        lines.wait_for("replayed ", 60.0)
        assert _robots_in_page(browser_page, url, tmp_path / "replay.png") >= MIN_ROBOT_PIXELS
    finally:
        _stop(view)
    assert (out / "run.rrd").stat().st_size > 0  # the replay wrote the missing recording
    assert _until_closed(ports) == []
