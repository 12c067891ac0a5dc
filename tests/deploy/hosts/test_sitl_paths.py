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
