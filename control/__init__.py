"""Pure maths of the papers' estimation and control laws: numpy, scipy, casadi and osqp only; no I/O, no asyncio, no Zenoh."""
