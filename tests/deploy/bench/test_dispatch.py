"""deploy/bench/dispatch.py: every bench name is a module with run(options); an unknown name is a one-line error."""

import importlib

import pytest

from deploy.bench import BENCHES, run_bench
from deploy.user_errors import UsageError
from tests.deploy.conftest import zenflock


def test_every_bench_is_a_module_with_run():
    for name in BENCHES:
        assert callable(importlib.import_module(f"deploy.bench.{name}").run), name


def test_unknown_bench_is_a_usage_error_naming_the_benches():
    for name in ("warp-drive", "transport_children", "dispatch"):
        with pytest.raises(UsageError, match=f"unknown bench '{name}'; try: scale, transport, qp"):
            run_bench(name)


@pytest.mark.processes
def test_unknown_bench_exits_2_with_one_line():
    result = zenflock("bench", "warp-drive", timeout_s=60)
    assert result.returncode == 2 and "unknown bench" in result.stderr
    assert result.stderr.strip().count("\n") == 0, result.stderr
