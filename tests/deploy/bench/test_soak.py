"""`zenflock bench soak` in a short form: a few agents in realtime, RSS growth per process reported."""

import json
import math

import pytest

from tests.deploy.conftest import zenflock

pytestmark = pytest.mark.processes


def test_short_soak_reports_rss_growth_per_process(tmp_path):
    out = tmp_path / "soak.json"
    # RSS is sampled every 2 s and growth counted from the 6th sample: 16 s gives the last sample something to say
    result = zenflock("bench", "soak", "--agents", "3", "--duration", "16", "--json", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert figures["agents"] == 3 and figures["agents_per_process"] == 1 and figures["processes"] == 5
    for key in ("rss_growth_percent_agent_max", "rss_growth_percent_agent_mean", "rss_growth_percent_world"):
        assert isinstance(figures[key], float) and math.isfinite(figures[key]), (key, figures[key])
    assert figures["rss_growth_percent_agent_mean"] <= figures["rss_growth_percent_agent_max"]
    assert "rss_growth_percent_agent_max" in result.stdout  # the printed table
