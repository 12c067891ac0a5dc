"""HOSTS.toml for `zenflock run --hosts` (deploy/hosts/layout.py) and the refusals before anything starts."""

import pytest

from deploy.hosts.layout import load_hosts
from deploy.hosts.netns import netns_available
from deploy.scenario import ScenarioError
from tests.deploy.conftest import SCENARIOS, zenflock


def test_hosts_put_the_world_host_first_and_every_agent_on_one_host(tmp_path):
    path = tmp_path / "h.toml"
    path.write_text('[[host]]\nname = "b"\nagents = [2]\n[[host]]\nname = "a"\nworld = true\nagents = [0, 1]\n')
    hosts = load_hosts(path, 3)
    assert [(h.name, h.world, h.agents) for h in hosts] == [("a", True, (0, 1)), ("b", False, (2,))]
    for text, message in (('[[host]]\nname = "a"\nagents = [0, 1]\n', "exactly one host has world = true"),
                          ('[[host]]\nname = "a"\nworld = true\nagents = [0]\n', "must be 0..2, each once"),
                          ('[[host]]\nname = "A B"\nworld = true\nagents = [0, 1, 2]\n', "host.0.name"),
                          ('[[host]]\nname = "a"\nworld = true\nagents = [0, 1, 2]\nram = 4\n', "ram")):
        path.write_text(text)
        with pytest.raises(ScenarioError, match=message):
            load_hosts(path, 3)


def test_netns_needs_root(monkeypatch):
    monkeypatch.setattr("os.geteuid", lambda: 1000)
    assert "need root" in netns_available()


@pytest.mark.processes
def test_bad_layouts_are_refused_in_one_line(tmp_path):
    path = tmp_path / "h.toml"
    path.write_text('[[host]]\nname = "a"\nworld = true\nagents = [0, 1, 2]\n[[host]]\nname = "b"\n'
                    'agents = [3, 4, 5, 6]\n')
    for args, message in ((["--netns"], "--netns needs --hosts"),
                          (["--hosts", str(path), "--router", "tcp/127.0.0.1:1"], "not both"),
                          (["--hosts", str(path), "--set", "agents.per_process=2"], "share a process")):
        done = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(tmp_path / "x"), *args)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert not (tmp_path / "x" / "logs").exists()
