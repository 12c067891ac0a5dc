"""Where PX4 SITL comes from (ZENFLOCK_PX4, a build folder), how instance numbers are picked (stale locks removed,
held ones skipped), and what `--sitl` / `--px4` refuse for a mixed swarm, in one line each."""

import fcntl
import tempfile
from pathlib import Path

import pytest

from deploy.hosts import px4_sitl
from deploy.hosts.px4_sitl import PX4_ENV, free_instance, px4_build_dir
from deploy.hosts.sitl_swarm import sitl_swarm_for_run
from deploy.scenario import load_scenario
from deploy.user_errors import UsageError
from tests.deploy.hosts.test_sitl_paths import fake_tree

ROOT = Path(__file__).resolve().parents[3]


def fake_build(root: Path) -> Path:
    (root / "bin").mkdir(parents=True)
    (root / "bin" / "px4").write_text("#!/bin/sh\n")
    (root / "bin" / "px4").chmod(0o755)
    (root / "etc" / "init.d-posix").mkdir(parents=True)
    (root / "etc" / "init.d-posix" / "rcS").write_text("")
    return root


def test_build_folder_from_the_environment_and_what_is_wrong_with_a_bad_one(tmp_path, monkeypatch):
    monkeypatch.delenv(PX4_ENV, raising=False)
    assert px4_build_dir() is None
    monkeypatch.setenv(PX4_ENV, str(tmp_path / "nothing"))
    with pytest.raises(ValueError, match="no executable .*bin/px4"):
        px4_build_dir()
    monkeypatch.setenv(PX4_ENV, str(fake_build(tmp_path / "build")))
    assert px4_build_dir() == tmp_path / "build"


def test_a_held_lock_is_skipped_and_a_stale_one_removed(monkeypatch, tmp_path):
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    first = free_instance(4)
    held = tmp_path / f"px4_lock-{first}"
    stale = tmp_path / f"px4_lock-{first + 1}"
    stale.write_text("")
    (tmp_path / f"px4-sock-{first + 1}").write_text("")
    with open(held, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)  # a running PX4 holds it (flock is per open file: a second open is refused)
        assert free_instance(first) == first + 1
    assert not stale.exists() and not (tmp_path / f"px4-sock-{first + 1}").exists()
    (tmp_path / f"px4-sock-{first + 2}").write_text("")  # a socket without its lock: left by a killed PX4
    assert free_instance(first + 2) == first + 2 and not (tmp_path / f"px4-sock-{first + 2}").exists()


def test_a_mixed_swarm_needs_both_firmwares_and_gets_one_instance_each(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    scenario = load_scenario(ROOT / "scenarios" / "mixed-sitl4.toml", {})
    with pytest.raises(UsageError, match=r"agents \[0, 1\] fly ardupilot .*give --sitl ARDUCOPTER"):
        sitl_swarm_for_run(None, scenario, None)
    arducopter = fake_tree(tmp_path / "ardupilot")
    with pytest.raises(UsageError, match=r"agents \[2, 3\] fly px4 .*give --px4 PX4_BUILD"):
        sitl_swarm_for_run(arducopter, scenario, None)
    mixed = sitl_swarm_for_run(arducopter, scenario, fake_build(tmp_path / "mixed"))
    assert [a for a, _ in mixed.instances] == ["ardupilot", "ardupilot", "px4", "px4"]
    assert mixed.urls[0].startswith("tcp:127.0.0.1:") and mixed.urls[2].startswith("udpin:127.0.0.1:")
    with pytest.raises(UsageError, match="--px4: .* is not a PX4 SITL build folder"):
        sitl_swarm_for_run(None, load_scenario(ROOT / "scenarios" / "px4sitl3.toml", {}), tmp_path)
    swarm = sitl_swarm_for_run(None, load_scenario(ROOT / "scenarios" / "px4sitl3.toml", {}),
                               fake_build(tmp_path / "b"))
    assert [a for a, _ in swarm.instances] == ["px4"] * 3
    assert len({n for _, n in swarm.instances}) == 3
    assert swarm.urls == [f"udpin:127.0.0.1:{px4_sitl.offboard_port(n)}" for _, n in swarm.instances]


def test_signing_is_refused_for_px4_agents_and_needs_the_mavlink_link():
    with pytest.raises(ValueError, match=r"PX4 does not check MAVLink 2 signatures.*agents \[2, 3\]"):
        load_scenario(ROOT / "scenarios" / "mixed-sitl4.toml", {"agents.mavlink_signing": True})
    with pytest.raises(ValueError, match="agents.autopilots has 2 entries"):
        load_scenario(ROOT / "scenarios" / "mixed-sitl4.toml", {"agents.autopilots": ["px4", "px4"]})
    signed = load_scenario(ROOT / "scenarios" / "sitl3.toml", {"agents.mavlink_signing": True})
    assert signed.agents.mavlink_signing and signed.agents.autopilot_of(2) == "ardupilot"
