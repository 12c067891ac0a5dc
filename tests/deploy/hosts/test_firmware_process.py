"""deploy/hosts/firmware_process.py: a firmware stand-in started in its own session, its log read, its group reaped."""

import os
import signal
import sys
import time

import pytest

from deploy.hosts.firmware_process import log_tail, start_logged, stop_group


@pytest.mark.processes
def test_a_started_firmware_logs_to_its_folder_and_its_whole_group_is_stopped(tmp_path):
    # the stand-in starts a child of its own (firmware forks helpers too) and ignores nothing: SIGTERM ends both
    code = ("import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
            "print('booted', flush=True); time.sleep(60)")
    process = start_logged([sys.executable, "-c", code], tmp_path, "fw.log")
    for _ in range(200):  # bounded: until it has written its line
        if "booted" in log_tail(tmp_path / "fw.log"):
            break
        time.sleep(0.05)  # poll interval of this bounded wait
    assert "booted" in log_tail(tmp_path / "fw.log")
    assert os.getpgid(process.pid) == process.pid  # a session (and process group) of its own
    assert stop_group(process, 5.0) == -signal.SIGTERM
    assert stop_group(process, 5.0) == -signal.SIGTERM  # stopping a stopped one is a no-op
    assert log_tail(tmp_path / "missing.log") == ""
