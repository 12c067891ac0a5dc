"""`zenflock bench faults --quick`: one seed at the clean point and at 60 % bursty loss."""

import json
import math
import subprocess
import sys

import pytest

pytestmark = pytest.mark.processes


def test_quick_faults_bench_writes_its_table_plot_and_figures(tmp_path):
    figures_path = tmp_path / "faults.json"
    result = subprocess.run([sys.executable, "-m", "deploy.cli", "bench", "faults", "--quick", "--duration", "3",
                             "--agents", "5", "--json", str(figures_path)], cwd=tmp_path, capture_output=True,
                            text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(figures_path.read_text())
    assert figures["runs"] == 2
    out = tmp_path / "runs" / "bench-faults"  # the bench writes beside where it runs
    rows = json.loads((out / "results.json").read_text())
    assert [(r["kind"], r["level"]) for r in rows] == [("iid", 0.0), ("bursty", 0.6)]
    assert all(r["runs"] == 1 for r in rows)
    for key in ("iid_0", "bursty_0.6"):
        assert math.isfinite(figures[f"final_max_bearing_error_deg_{key}"]), key
    assert (out / "table.md").read_text().count("\n") == 2 + 2
    assert (out / "faults.png").stat().st_size > 1000
    assert len(list((out / "runs").iterdir())) == 2
