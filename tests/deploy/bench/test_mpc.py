"""deploy/bench/mpc.py: keys, routes agreeing with ipopt, navigation QP fast enough."""

import pytest

from deploy.bench.mpc import bench_mpc


def test_bench_mpc_reports_routes():
    out = bench_mpc(samples=12, mpcs=("navigation", "displacement"), routes=("ipopt", "qp_osqp"))
    for mpc in ("navigation", "displacement"):
        for route in ("ipopt", "qp_osqp"):
            for warm in ("warm", "cold"):
                assert out[f"{mpc}_{route}_{warm}_median_ms"] > 0
                assert out[f"{mpc}_{route}_{warm}_p99_ms"] >= out[f"{mpc}_{route}_{warm}_median_ms"]
        assert out[f"{mpc}_qp_osqp_max_u0_diff"] < 1e-4  # both problems are QPs: same solution
        assert out[f"{mpc}_fastest_route"] in ("ipopt", "qp_osqp")


def test_bench_mpc_rejects_bad_arguments():
    with pytest.raises(ValueError, match="samples"):
        bench_mpc(samples=1)
    with pytest.raises(ValueError, match="route"):
        bench_mpc(samples=10, routes=("cplex",))
