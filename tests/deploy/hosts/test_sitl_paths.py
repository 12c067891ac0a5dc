"""Where the SITL binary and its defaults come from: ZENFLOCK_ARDUCOPTER, ZENFLOCK_ARDUCOPTER_DEFAULTS, the tree."""

import pytest

from deploy.hosts.sitl import ARDUCOPTER_ENV, DEFAULTS_ENV, DEFAULTS_IN_TREE, arducopter_binary, copter_defaults


def fake_tree(root):
    binary = root / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    (root / DEFAULTS_IN_TREE).parent.mkdir(parents=True)
    (root / DEFAULTS_IN_TREE).write_text("FRAME_TYPE 0\n")
    return binary


def test_binary_and_defaults_from_the_environment_or_the_build_tree(tmp_path, monkeypatch):
    monkeypatch.delenv(ARDUCOPTER_ENV, raising=False)
    monkeypatch.delenv(DEFAULTS_ENV, raising=False)
    assert arducopter_binary() is None
    binary = fake_tree(tmp_path / "ardupilot")
    monkeypatch.setenv(ARDUCOPTER_ENV, str(binary))
    assert arducopter_binary() == binary
    assert copter_defaults(binary) == tmp_path / "ardupilot" / DEFAULTS_IN_TREE  # found above the binary
    mine = tmp_path / "mine.parm"
    mine.write_text("FRAME_TYPE 0\n")
    monkeypatch.setenv(DEFAULTS_ENV, str(mine))
    assert copter_defaults(binary) == mine  # the variable wins


def test_bad_paths_say_which_variable_to_set(tmp_path, monkeypatch):
    monkeypatch.setenv(ARDUCOPTER_ENV, str(tmp_path / "missing"))
    with pytest.raises(ValueError, match=ARDUCOPTER_ENV):
        arducopter_binary()
    lone = tmp_path / "arducopter"
    lone.write_text("")
    monkeypatch.delenv(DEFAULTS_ENV, raising=False)
    with pytest.raises(ValueError, match=DEFAULTS_ENV):
        copter_defaults(lone)


def test_a_stopped_swarm_keeps_each_firmwares_console_and_flight_logs(tmp_path):
    from deploy.hosts.px4_sitl import Px4Instance
    from deploy.hosts.sitl import SitlInstance
    from deploy.hosts.sitl_swarm import SitlSwarm

    class Exited:
        pid, returncode = 0, 0

        def poll(self):
            return 0

    px4_dir, copter_dir = tmp_path / "work" / "sitl0", tmp_path / "work" / "sitl1"
    (px4_dir / "log" / "2026-12-25").mkdir(parents=True)
    (px4_dir / "log" / "2026-12-25" / "08_07_35.ulg").write_bytes(b"ULog")
    (px4_dir / "px4.log").write_text("px4 starting.")
    (copter_dir / "logs").mkdir(parents=True)
    (copter_dir / "logs" / "00000001.BIN").write_bytes(b"BIN")
    (copter_dir / "arducopter.log").write_text("Starting sketch")
    swarm = SitlSwarm(None, None, [("px4", 0), ("ardupilot", 0)],
                      running=[Px4Instance(Exited(), 0, px4_dir), SitlInstance(Exited(), 0, copter_dir)],
                      _root=tmp_path / "work")
    swarm.stop(tmp_path / "logs")
    logs = tmp_path / "logs"
    assert (logs / "sitl-0.log").read_text() == "px4 starting." and (logs / "sitl-1.log").read_text() == "Starting sketch"
    assert (logs / "sitl-0" / "08_07_35.ulg").read_bytes() == b"ULog"
    assert (logs / "sitl-1" / "00000001.BIN").read_bytes() == b"BIN"
    assert not (tmp_path / "work").exists()  # the working folders are gone
