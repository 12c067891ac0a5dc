"""The suite's rule that a test which starts a process carries @pytest.mark.processes, as a pytest plugin."""

from __future__ import annotations

import functools
import multiprocessing.util
import os
import subprocess

import pytest

# Every way the standard library starts a process ends in one of these: subprocess (and asyncio's subprocesses,
# os.popen) in Popen._execute_child; multiprocessing's spawn and forkserver contexts in util.spawnv_passfds; its fork
# context, os.spawn*, pty.fork and plain forks in os.fork / os.forkpty; os.posix_spawn[p]; os.system.
_STARTERS = ((subprocess.Popen, "_execute_child"), (multiprocessing.util, "spawnv_passfds"), (os, "fork"),
             (os, "forkpty"), (os, "posix_spawn"), (os, "posix_spawnp"), (os, "system"))


class ProcessGuard:
    """Refuses a process started while an unmarked test is being set up, run or torn down (its fixtures of any
    scope included), and fails an unmarked test that uses a fixture which started a process for an earlier test."""

    def __init__(self) -> None:
        self.item: pytest.Item | None = None  # the test whose setup, call or teardown is under way
        self.fixtures: list[pytest.FixtureDef] = []  # the fixtures being set up, innermost last
        self.starters: set[int] = set()  # id() of each FixtureDef that started a process
        self._patches: list[pytest.MonkeyPatch] = []  # one per session (an in-process run nests one)

    def install(self) -> None:
        patches = pytest.MonkeyPatch()
        for owner, name in _STARTERS:
            if hasattr(owner, name):
                patches.setattr(owner, name, self._guarded(getattr(owner, name), name))
        self._patches.append(patches)

    def uninstall(self) -> None:
        self._patches.pop().undo()

    def _guarded(self, start, name: str):
        @functools.wraps(start)
        def guarded(*args, **kwargs):
            item = self.item
            if item is not None:
                if item.get_closest_marker("processes") is None:
                    raise RuntimeError(f"{item.nodeid} starts a process ({name}): mark it @pytest.mark.processes")
                self.starters.update(id(fixture) for fixture in self.fixtures)
            return start(*args, **kwargs)
        return guarded

    def check_fixtures(self, item: pytest.Item) -> None:
        """An unmarked test may not use a fixture (of module or session scope) that started a process."""
        if item.get_closest_marker("processes") is not None:
            return
        info = getattr(item, "_fixtureinfo", None)
        for name, defs in (info.name2fixturedefs.items() if info is not None else ()):
            if any(id(fixture) in self.starters for fixture in defs):
                raise RuntimeError(f"{item.nodeid} uses the fixture {name!r}, which starts a process: "
                                   f"mark it @pytest.mark.processes")


_GUARD = ProcessGuard()


def pytest_sessionstart(session: pytest.Session) -> None:
    _GUARD.install()


def pytest_sessionfinish(session: pytest.Session) -> None:
    _GUARD.uninstall()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem):
    outer, _GUARD.item = _GUARD.item, item  # outer: a test running this suite in-process (pytester's inline run)
    try:
        yield
    finally:
        _GUARD.item = outer


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    _GUARD.check_fixtures(item)


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef: pytest.FixtureDef, request):
    _GUARD.fixtures.append(fixturedef)
    try:
        yield
    finally:
        _GUARD.fixtures.pop()
