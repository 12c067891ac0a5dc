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


def test_the_probe_times_its_workload():
    assert 0.0 < python_probe_ms(repeats=2) < 10_000.0
    load = load_average()
    assert load is None or load >= 0.0
