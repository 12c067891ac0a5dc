"""The processes guard (tests/process_guard.py) fails an unmarked test for each way of starting a process, fixtures of
module scope included, and lets a marked one through: small suites run under it in a pytest subprocess."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Each unmarked test starts a process one way; if the guard let it through, the test passes (the child exits at once).
UNMARKED = '''
import multiprocessing, os, subprocess, sys

def test_fork():
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)

def test_posix_spawn():
    os.waitpid(os.posix_spawn("/bin/true", ["true"], dict(os.environ)), 0)

def test_system():
    assert os.system("true") == 0

def test_fork_context():
    process = multiprocessing.get_context("fork").Process(target=int)
    process.start()
    process.join(10)

def test_spawn_context():
    process = multiprocessing.get_context("spawn").Process(target=int)
    process.start()
    process.join(30)

def test_subprocess():
    subprocess.run(["true"], check=True, timeout=10)
'''

# A module-scoped fixture that starts a process: the first test to use it is marked (it may start it), the second
# is not (it may not use it); in the second module, an unmarked test is the first to set it up.
MODULE_FIXTURE = '''
import subprocess
import pytest

@pytest.fixture(scope="module")
def started():
    return subprocess.run(["true"], timeout=10).returncode

@pytest.mark.processes
def test_marked_first(started):
    assert started == 0

def test_unmarked_after(started):
    assert started == 0
'''

MODULE_FIXTURE_UNMARKED_FIRST = '''
import os
import pytest

@pytest.fixture(scope="module")
def forked():
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    return os.waitpid(pid, 0)[1]

def test_unmarked_first(forked):
    assert forked == 0
'''

MARKED = '''
import multiprocessing, os
import pytest

@pytest.mark.processes
def test_marked_may_start_processes():
    assert os.system("true") == 0
    os.waitpid(os.posix_spawn("/bin/true", ["true"], dict(os.environ)), 0)
    process = multiprocessing.get_context("fork").Process(target=int)
    process.start()
    process.join(10)
    assert process.exitcode == 0
'''


@pytest.mark.processes
def test_guard_refuses_every_way_an_unmarked_test_starts_a_process(pytester: pytest.Pytester, monkeypatch):
    pytester.makeconftest('pytest_plugins = ["tests.process_guard"]')
    pytester.makeini("[pytest]\nmarkers =\n    processes: starts processes\n")
    pytester.makepyfile(test_unmarked=UNMARKED, test_module_fixture=MODULE_FIXTURE,
                        test_module_fixture_first=MODULE_FIXTURE_UNMARKED_FIRST, test_marked=MARKED)
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    monkeypatch.setenv("COLUMNS", "400")  # the short summary keeps each reason whole
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-rA", timeout=120)
    for test, how in (("test_fork", "fork"), ("test_posix_spawn", "posix_spawn"), ("test_system", "system"),
                      ("test_fork_context", "fork"), ("test_spawn_context", "spawnv_passfds"),
                      ("test_subprocess", "_execute_child")):
        result.stdout.fnmatch_lines([f"FAILED test_unmarked.py::{test} - RuntimeError: *starts a process ({how})*"])
    for line in ("PASSED test_module_fixture.py::test_marked_first",
                 "ERROR test_module_fixture.py::test_unmarked_after - RuntimeError: *uses the fixture 'started', "
                 "which starts a process*",
                 "ERROR test_module_fixture_first.py::test_unmarked_first - RuntimeError: *starts a process (fork)*",
                 "PASSED test_marked.py::test_marked_may_start_processes"):
        result.stdout.fnmatch_lines([line])
    result.assert_outcomes(passed=2, failed=6, errors=2)
