"""The machine's state beside a benchmark's figures: a probe's time and the CPU time other guests stole."""

from deploy.bench.machine_probe import cpu_ticks, load_average, python_probe_ms, steal_fraction


def test_steal_is_the_share_of_all_cpu_time_between_two_readings(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 800 10 0 5 35 0 0\ncpu0 1 2 3\n")
    before = cpu_ticks(stat)
    assert before == (35, 1000)
    stat.write_text("cpu  150 0 70 1000 10 0 5 65 0 0\n")  # 300 more jiffies, 30 of them stolen
    assert steal_fraction(before, cpu_ticks(stat)) == 0.1
    assert cpu_ticks(tmp_path / "missing") is None
    assert steal_fraction(None, before) is None and steal_fraction(before, before) is None


def test_the_probe_is_the_median_time_of_its_workload_runs(monkeypatch):
    """On a clock the test sets, runs of 10, 30 and 20 ms give 20 ms: each run timed alone, the median taken (a
    mean would say 20 too, so a fourth run of 100 ms tells them apart: median 25, mean 40)."""
    from deploy.bench import machine_probe
    runs: list[int] = []
    monkeypatch.setattr(machine_probe, "_workload", lambda: runs.append(1) or 0.0)
    ticks = iter([0.0, 0.010, 1.0, 1.030, 2.0, 2.020, 3.0, 3.100])
    monkeypatch.setattr(machine_probe.time, "perf_counter", lambda: next(ticks))
    assert python_probe_ms(repeats=3) == 20.0 and len(runs) == 3
    assert python_probe_ms(repeats=1) == 100.0 and len(runs) == 4


def test_the_real_probe_runs_its_workload_and_reads_the_load():
    """Unpatched: a positive, finite time (how long is a bench figure: tests never bound wall time)."""
    import math
    assert math.isfinite(probe := python_probe_ms(repeats=1)) and probe > 0.0
    load = load_average()
    assert load is None or load >= 0.0
