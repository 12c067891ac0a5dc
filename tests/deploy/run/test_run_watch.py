"""RunWatch (deploy/run/outcome.py) on stand-in processes: agent processes killed together a few ms apart fail the run
as "all agents", one that dies alone fails it under its own name once AGENT_DEATH_GRACE_S has passed."""

import pytest

import deploy.run.outcome as outcome
from deploy.run.outcome import RunWatch, RuntimeFailure


class _Popen:
    def __init__(self) -> None:
        self.returncode = None


class _Child:
    def __init__(self) -> None:
        self.popen = _Popen()

    @property
    def alive(self) -> bool:
        return self.popen.returncode is None

    def kill(self) -> None:
        self.popen.returncode = -9


class _Procs:
    def __init__(self, names) -> None:
        self.children = {name: _Child() for name in names}


@pytest.fixture
def clock(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(outcome.time, "monotonic", lambda: now[0])
    return now


def _watch(procs):
    return RunWatch(procs, lambda: set(), own_router=False, stall_limit_s=60.0)


def _check(watch, clock, at_s):
    clock[0] = 100.0 + at_s
    watch.check(world_progress=at_s, world_final=False, agents_alive=0)


def test_processes_killed_together_fail_the_run_as_all_agents(clock):
    procs = _Procs(["world", "agents-0", "agents-1", "agents-2"])
    watch = _watch(procs)
    _check(watch, clock, 0.0)
    procs.children["agents-0"].kill()
    _check(watch, clock, 0.1)  # a check between two of the kills: not yet a failure
    procs.children["agents-1"].kill()
    procs.children["agents-2"].kill()
    with pytest.raises(RuntimeFailure) as failure:
        _check(watch, clock, 0.2)
    assert failure.value.what == "all agents" and failure.value.signal_name == "SIGKILL"


def test_one_process_dying_alone_fails_the_run_under_its_name_after_the_grace(clock):
    procs = _Procs(["world", "agents-0", "agents-1"])
    watch = _watch(procs)
    procs.children["agents-1"].kill()
    _check(watch, clock, 0.0)
    _check(watch, clock, 0.1 + outcome.AGENT_DEATH_GRACE_S / 2)
    with pytest.raises(RuntimeFailure) as failure:
        _check(watch, clock, 0.2 + outcome.AGENT_DEATH_GRACE_S)
    assert failure.value.what == "agents-1"


def test_without_the_grace_the_check_between_two_kills_names_the_first(clock, monkeypatch):
    """Control: the race the grace closes."""
    monkeypatch.setattr(outcome, "AGENT_DEATH_GRACE_S", 0.0)
    procs = _Procs(["world", "agents-0", "agents-1"])
    watch = _watch(procs)
    procs.children["agents-0"].kill()
    with pytest.raises(RuntimeFailure) as failure:
        _check(watch, clock, 0.0)
    assert failure.value.what == "agents-0"
