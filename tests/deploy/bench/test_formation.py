"""deploy/bench/formation.py: a small formation converges and reports its step times and degree."""

from deploy.bench.formation import bench_formation_scaling


def test_bench_formation_scaling_converges_for_five_agents():
    scaling = bench_formation_scaling(agent_counts=(5,), max_iterations=2000)
    assert scaling["n5_iterations_to_converge"] is not None
    assert scaling["n5_time_per_iteration_s"] > 0.0 and scaling["n5_mean_degree"] == 4.0
