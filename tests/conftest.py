"""Fixtures every test package may use, and the rule that a test which starts a process says so."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, before any test module imports mujoco
# The suite starts ~1000 Python processes (each run: supervisor, router, world, agents). Under PYTHONDONTWRITEBYTECODE
# every one compiled the tree's modules again: ~1 s of CPU per bearing7 run (measured, `/usr/bin/time` user). The
# processes the tests start share compiled bytecode in a cache outside the tree instead, which stays as clean.
if os.environ.pop("PYTHONDONTWRITEBYTECODE", None) is not None:
    import tempfile
    os.environ.setdefault("PYTHONPYCACHEPREFIX", os.path.join(tempfile.gettempdir(), f"zenflock-pycache-{os.getuid()}"))

import pytest

from deploy.run.processes import free_tcp_port
from transport.router import router_config
from transport.session import open_raw_session
from tests.reaping import terminate_and_reap


# pytester: tests/test_suite_rules.py runs small suites of its own; process_guard: a test that starts a process
# carries @pytest.mark.processes, so that `make test-fast` (-m "not processes") stays fast
pytest_plugins = ["pytester", "tests.process_guard"]


def pytest_configure(config):
    """pyproject's `timeout` only bounds a test when pytest-timeout is loaded: without it, refuse to run at all."""
    if not config.pluginmanager.hasplugin("timeout"):
        raise pytest.UsageError("pytest-timeout is not installed, so no test would be bounded in time: "
                                "pip install -e '.[test]'")
    _build_the_font_cache()


def _build_the_font_cache() -> None:
    """Matplotlib's font list, built now if this machine has none: building it runs `fc-list`, a process, which
    the process guard would refuse inside the first unmarked test that plots (on a fresh machine the reproductions'
    tests failed so, and passed on every later run, once some marked test had built it)."""
    import glob

    import matplotlib
    if not glob.glob(os.path.join(matplotlib.get_cachedir(), "fontlist-*.json")):
        import matplotlib.font_manager  # noqa: F401 - builds and writes the font list


@pytest.fixture
def loopback_router():
    """A Zenoh router session on a free 127.0.0.1 port, closed after the test: yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_raw_session(router_config([endpoint]))
    yield endpoint
    router.close()


@pytest.fixture(scope="session")
def ros_master():
    """Debian's rosmaster on a free loopback port for the session (rospy has one node per process, bound to one master
    for good): yields its URI; stopped after the session, and by the kernel if pytest is killed."""
    import asyncio
    import shutil
    import subprocess

    from deploy.run.processes import term_with_parent, until_listening
    from tests.ros_tools import missing_ros, tool_env
    why = missing_ros()
    if why:
        pytest.skip(why)
    port = free_tcp_port()
    uri = f"http://127.0.0.1:{port}/"
    proc = subprocess.Popen([shutil.which("rosmaster"), "--core", "-p", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=tool_env(uri), preexec_fn=term_with_parent)
    try:
        assert asyncio.run(until_listening(f"tcp/127.0.0.1:{port}", proc, timeout_s=60.0)), "rosmaster not listening"
        yield uri
    finally:
        terminate_and_reap(proc, 10)
