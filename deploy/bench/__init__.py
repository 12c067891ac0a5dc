"""`zenflock bench NAME`: benchmarks that print flat figures with SI units in the keys, one module per bench.

Each bench module (scale, soak, faults, transport, qp, formation, perception, mpc) has `run(options)`, what the CLI
calls; dispatch.py picks the module by name. As part of deploy/ this package may import every other package; the
benches that measure the runtime (scale, soak, faults, transport) start real processes on 127.0.0.1.
"""

from deploy.bench.dispatch import BENCHES, BenchOptions, print_figures, run_bench

__all__ = ["BENCHES", "BenchOptions", "print_figures", "run_bench"]
