"""A run's outcome is a fact: the runtime failing mid-run (world, router, every agent, a full disk) or a signal ends it
loudly (status, one line, exit code) with every process reaped and summary.json written; stalls show in the summary."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.deploy.conftest import ROOT, SCENARIOS, summary
from transport.messages import WorldStatusMsg, decode
from transport.session import SessionConfig, open_raw_session

pytestmark = pytest.mark.processes

# 3 robots, short: what is checked is how a run ends, not the formation
SMALL = ["--agents", "3", "--set", 'graph.edges="knn:2"']


def start_run(out: Path, *args: str, preexec_fn=None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(SCENARIOS / "bearing7.toml"), "--out",
                             str(out), "--quiet", *SMALL, *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn)


def until(predicate, timeout_s: float, what: str):
    """predicate()'s first truthy value, polled; fails the test after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def children(run: subprocess.Popen) -> dict[str, psutil.Process]:
    """The run's processes by role: router, world, agents-<first id>."""
    out = {}
    for proc in psutil.Process(run.pid).children(recursive=True):
        try:
            cmd = proc.cmdline()
        except psutil.Error:
            continue
        if "router" in cmd:
            out["router"] = proc
        elif "world" in cmd:
            out["world"] = proc
        elif "agent" in cmd:
            out[f"agents-{cmd[cmd.index('--ids') + 1].split(',')[0]}"] = proc
    return out


def wait_until_stepping(run: subprocess.Popen, agents: int = 3, timeout_s: float = 120.0,
                        min_step: int = 10) -> dict[str, psutil.Process]:
    """Block until the run's world publishes a status at step >= min_step (the clock runs); the run's processes."""
    def spawned() -> dict | None:
        assert run.poll() is None, run.communicate()[1][-2000:]
        found = children(run)
        return found if {"router", "world"} <= found.keys() and len(found) == agents + 2 else None

    procs = until(spawned, timeout_s, "the run's processes")
    cmd = procs["router"].cmdline()
    session = open_raw_session(SessionConfig(connect=(cmd[cmd.index("--listen") + 1],)))
    try:
        subscriber = session.declare_subscriber("zf/*/world/status")

        def stepping() -> bool:
            assert run.poll() is None, run.communicate()[1][-2000:]
            while (sample := subscriber.try_recv()) is not None:
                if decode(bytes(sample.payload), WorldStatusMsg).step >= min_step:
                    return True
            return False

        until(stepping, timeout_s, "the world to step")
    finally:
        session.close()
    return procs


def finish(run: subprocess.Popen, timeout_s: float = 60.0) -> tuple[int, str]:
    _, stderr = run.communicate(timeout=timeout_s)
    return run.returncode, stderr


def assert_all_reaped(procs: dict[str, psutil.Process]) -> None:
    alive = [name for name, p in procs.items() if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert alive == []


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.strip()]


@pytest.mark.parametrize("victim", ["world", "router"])
def test_a_runtime_process_killed_mid_run_fails_the_run(tmp_path, victim):
    out = tmp_path / victim
    run = start_run(out, "--set", "duration_s=60")
    try:
        procs = wait_until_stepping(run)
        procs[victim].send_signal(signal.SIGKILL)
        code, stderr = finish(run)
    finally:
        if run.poll() is None:
            run.kill()
    assert code == 1
    lines = error_lines(stderr)
    assert len(lines) == 1 and lines[0].startswith("error: run failed:") and "SIGKILL" in lines[0], stderr
    assert_all_reaped(procs)
    s = summary(out)
    assert s["status"] == "failed" and s["converged"] is False
    assert s["failure"]["what"] == victim and s["failure"]["signal"] == "SIGKILL"
    assert s["failure"]["exit_code"] is None and 0.0 < s["failure"]["at_sim_s"] < 60.0
    assert s["deaths_seen"] == []  # the agents' processes live on; a lost router is not their death


def test_every_agent_process_dying_fails_the_run(tmp_path):
    out = tmp_path / "agents"
    run = start_run(out, "--set", "duration_s=60")
    try:
        procs = wait_until_stepping(run)
        for name, proc in procs.items():
            if name.startswith("agents-"):
                proc.send_signal(signal.SIGKILL)
        code, stderr = finish(run)
    finally:
        if run.poll() is None:
            run.kill()
    assert code == 1 and len(error_lines(stderr)) == 1, stderr
    assert_all_reaped(procs)
    s = summary(out)
    assert s["status"] == "failed" and s["converged"] is False
    assert s["failure"]["what"] == "all agents" and s["failure"]["signal"] == "SIGKILL"


def test_sigint_interrupts_with_a_partial_summary(tmp_path):
    out = tmp_path / "interrupted"
    run = start_run(out, "--set", "duration_s=60")
    try:
        procs = wait_until_stepping(run)
        run.send_signal(signal.SIGINT)
        code, stderr = finish(run)
    finally:
        if run.poll() is None:
            run.kill()
    assert code == 130 and len(error_lines(stderr)) == 1 and "interrupted" in stderr, stderr
    assert_all_reaped(procs)
    s = summary(out)
    assert s["status"] == "interrupted" and s["converged"] is False
    assert 0.0 < s["duration_sim_s"] < 60.0  # what was recorded until the signal
    assert s["deaths_seen"] == []             # the agents stopped because the run did


def _mount_small_tmpfs(folder: Path) -> bool:
    folder.mkdir()
    if os.geteuid() != 0:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(folder)],
                          capture_output=True).returncode == 0


def kill_all(run: subprocess.Popen, procs: dict[str, psutil.Process]) -> None:
    for proc in [*procs.values(), psutil.Process(run.pid)] if run.poll() is None else procs.values():
        try:
            proc.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(list(procs.values()), timeout=10)
    if run.poll() is None:
        run.wait(timeout=10)


def unmount(folder: Path) -> None:
    """umount, retried while a process that is ending still holds a file there; lazily as a last resort."""
    try:
        until(lambda: subprocess.run(["umount", str(folder)], capture_output=True).returncode == 0, 10.0,
              f"umount {folder}")
    except AssertionError:
        subprocess.run(["umount", "-l", str(folder)], check=True)
        raise


def test_a_full_disk_fails_the_run_quickly_and_leaves_no_process(tmp_path):
    """`--out` on a 2 MB tmpfs filled to its last 16 kB (RLIMIT_FSIZE of 16 kB instead where mounting is refused)."""
    disk = tmp_path / "disk"
    mounted = _mount_small_tmpfs(disk)
    try:
        limit = None
        if mounted:
            free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
            (disk / "filler").write_bytes(b"\0" * (free - 16_000))
        else:
            def limit():  # writes past 16 kB fail with EFBIG (Python ignores SIGXFSZ)
                import resource
                resource.setrlimit(resource.RLIMIT_FSIZE, (16_000, 16_000))
        run = start_run(disk / "run", "--set", "duration_s=2", preexec_fn=limit)
        procs: dict[str, psutil.Process] = {}
        try:
            procs = wait_until_stepping(run)
            code, stderr = finish(run, timeout_s=10.0)  # the run's 2 s of sim time, its failure and every exit
        finally:
            kill_all(run, procs)  # a run that hung must not keep the tmpfs busy
        assert code == 1, stderr
        assert "Traceback" not in stderr and len(error_lines(stderr)) == 1, stderr
        assert "could not write" in stderr
        assert_all_reaped(procs)
        # summary.json is attempted first (small): when the disk still took it, it says which write failed; when
        # not, the run's one line says no summary was written (either way the run tells which)
        if (disk / "run" / "summary.json").exists():
            s = summary(disk / "run")
            assert s["status"] == "failed" and s["failure"]["what"].startswith("write "), s
            assert f"summary in {disk / 'run' / 'summary.json'}" in stderr, stderr
        else:
            assert "no summary written" in stderr and "summary.json" in stderr, stderr
    finally:
        if mounted:
            unmount(disk)


def test_a_clean_run_completes_with_no_deaths(tmp_path):
    out = tmp_path / "clean"
    run = start_run(out, "--set", "duration_s=4")
    code, stderr = finish(run, timeout_s=180)
    assert code == 0, stderr[-2000:]
    s = summary(out)
    assert s["status"] == "completed" and "failure" not in s
    assert s["deaths_seen"] == []  # the agents' shutdown at the end is not a death
    # lockstep: nothing late however busy the machine (overruns are a realtime world's count)
    assert s["reproducible"] is True and s["world_step_overruns"] == 0


def test_a_stopped_world_shows_its_stall_in_a_realtime_summary(tmp_path):
    out = tmp_path / "stalled"
    run = start_run(out, "--set", 'mode="realtime"', "--set", "duration_s=6")
    try:
        procs = wait_until_stepping(run)
        procs["world"].send_signal(signal.SIGSTOP)
        stopped = time.monotonic()
        until(lambda: time.monotonic() - stopped >= 3.0, 5.0, "3 s of a stopped world")
        procs["world"].send_signal(signal.SIGCONT)
        code, stderr = finish(run)
    finally:
        if run.poll() is None:
            run.kill()
    assert code == 0, stderr[-2000:]
    s = summary(out)
    assert s["status"] == "completed"
    assert s["world_step_overruns"] >= 1 and s["world_stall_s"] >= 2.5
    # the 3 s the world lost are not made up in a burst: its sim time fell behind the wall clock
    assert s["realtime_factor"] < 6.0 / (6.0 + 2.5)
    assert json.loads((out / "resources.json").read_text())["world_longest_step_gap_s"] >= 2.5


CRASHING_LAW = r'''
import os
import sys
from agent.algorithm import Law

if os.environ.get("ZENFLOCK_PARENT_PID"):  # in a run's child process only: the supervisor's own check passes
    print("Traceback (most recent call last):\n  a crash of several lines\nRuntimeError: no driver", file=sys.stderr,
          flush=True)
    os._exit(3)


class Still(Law):
    def velocity(self, obs):
        return (0.0, 0.0, 0.0)
'''


def test_an_agent_process_dying_at_start_up_is_one_line_naming_it(tmp_path):
    (tmp_path / "crash_laws.py").write_text(CRASHING_LAW)
    scenario = tmp_path / "crash.toml"
    scenario.write_text('name = "crash"\nduration_s = 5.0\n[agents]\ncount = 3\n[graph]\nedges = "knn:2"\n'
                        '[control]\nlaw = "crash_laws:Still"\n')
    result = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(scenario), "--out", str(tmp_path / "run"),
                             "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = error_lines(result.stderr)
    assert result.returncode == 1 and len(lines) == 1, result.stderr[-2000:]
    assert lines[0].startswith("error: agents-") and "exited with code 3 before the run started" in lines[0]
    assert "RuntimeError: no driver" in lines[0] and "logs/agents-" in lines[0]  # its last words, and where the rest is
