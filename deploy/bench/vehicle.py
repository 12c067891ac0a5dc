"""`zenflock bench vehicle`: velocity step and sine responses through the whole stack (link, autopilot, physics, state).

Per axis x, y, z: overshoot, 10-90 % rise time, 2 % settling time and steady-state error of a 1 m/s step, a
first-order-plus-delay fit of it, the velocity loop's gain and phase at 0.5, 1 and 2 Hz (a 0.2 m/s sine) and a
first-order-plus-delay fit of those (the small-signal loop as the agent sees it: its setpoints at its own rate). The
drivers are in vehicle_drive.py, the maths in vehicle_response.py; the figures are on sim time, not wall time.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from deploy.bench.dispatch import BenchOptions
from deploy.bench.vehicle_drive import AXES, QUICK_PROGRAM, Program, Trace, drive_mavlink_lockstep, drive_world
from deploy.bench.vehicle_response import (first_order_plus_delay, lag_from_frequency_response, sine_gain_phase,
                                          step_metrics)
from deploy.user_errors import UsageError

VEHICLES = ("quadrotor", "point")
LINKS = ("zenoh", "mavlink")


def response_figures(traces: list[Trace], program: Program) -> dict:
    """The flat figures of one run: `<axis>_<figure>` for every axis of `traces`."""
    figures: dict = {}
    for trace in traces:
        axis = AXES[trace.axis]
        time_s, velocity, setpoint = trace.arrays()
        step_start_s = trace.command_time_s[int(np.argmax(np.array(trace.command_mps) >= 1.0))]
        # the hold's last 0.2 s are left out: in realtime a setpoint's sim time is known to within a step
        step_end_s = step_start_s + program.step_hold_s - 0.2
        metrics = step_metrics(time_s, velocity, step_start_s, step_end_s, 1.0)
        figures[f"{axis}_overshoot"] = metrics.overshoot
        figures[f"{axis}_rise_time_s"] = metrics.rise_time_s
        figures[f"{axis}_settling_time_s"] = metrics.settling_time_s
        figures[f"{axis}_steady_state_error"] = metrics.steady_state_error
        tau_s, delay_s = first_order_plus_delay(time_s, velocity, step_start_s, step_end_s, 1.0)
        figures[f"{axis}_lag_time_constant_s"] = tau_s
        figures[f"{axis}_lag_delay_s"] = delay_s
        sines = []
        for frequency_hz, start_s, end_s in program.sine_windows():
            # the first period is the transient; the fit uses whole periods after it
            inside = (time_s >= start_s + 1.0 / frequency_hz) & (time_s < end_s)
            gain, phase_deg = sine_gain_phase(time_s[inside], setpoint[inside], velocity[inside], frequency_hz)
            figures[f"{axis}_gain_{frequency_hz:g}hz"] = gain
            figures[f"{axis}_phase_deg_{frequency_hz:g}hz"] = phase_deg
            sines.append((frequency_hz, gain, phase_deg))
        if len(sines) >= 2:  # the small-signal loop (what deploy/metrics/vehicle_lag.py stores per vehicle)
            tau_s, delay_s = lag_from_frequency_response(*zip(*sines))
            figures[f"{axis}_loop_time_constant_s"] = tau_s
            figures[f"{axis}_loop_delay_s"] = delay_s
    return figures


def plot_steps(path: Path, traces: list[Trace], program: Program, title: str) -> None:
    """Setpoint and response of every axis over the whole program, one panel per axis (PNG, matplotlib Agg)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, panels = plt.subplots(len(traces), 1, figsize=(9, 2.4 * len(traces)), sharex=True)
    for panel, trace in zip(np.atleast_1d(panels), traces):
        time_s, velocity, setpoint = trace.arrays()
        panel.step(time_s, setpoint, where="post", color="0.5", label="setpoint")
        panel.plot(time_s, velocity, color="C0", label="velocity (state back)")
        panel.axhspan(0.98, 1.02, xmin=0, xmax=1, color="C2", alpha=0.15, label="2 % band")
        panel.set_ylabel(f"v{AXES[trace.axis]} (m/s)")
        panel.grid(alpha=0.3)
    np.atleast_1d(panels)[0].legend(loc="upper right", fontsize=8)
    np.atleast_1d(panels)[0].set_title(title)
    np.atleast_1d(panels)[-1].set_xlabel("time (s, sim)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def bench_vehicle(vehicle: str = "quadrotor", link: str = "zenoh", *, quick: bool = False, lockstep: bool = False,
                  plot_path: Path | None = None, rate_hz: float = 20.0) -> dict:
    """Fly the program and return its figures. link zenoh: the world process in lockstep; link mavlink: the world
    process in realtime, or (lockstep True) its physics and endpoints in this process on sim time."""
    if vehicle not in VEHICLES:
        raise UsageError(f"--vehicle must be one of {', '.join(VEHICLES)}: got {vehicle!r}")
    if link not in LINKS:
        raise UsageError(f"--link must be one of {', '.join(LINKS)}: got {link!r}")
    if link == "mavlink" and vehicle != "quadrotor":
        raise UsageError("--link mavlink needs --vehicle quadrotor (the autopilots fly quadrotors)")
    program = QUICK_PROGRAM if quick else Program()
    if link == "mavlink" and lockstep:
        traces, mode = drive_mavlink_lockstep(program, rate_hz), "lockstep (endpoints in process)"
    else:
        traces = drive_world(vehicle, link, program, rate_hz)
        mode = "realtime" if link == "mavlink" else "lockstep"
    figures = {"vehicle": vehicle, "link": link, "mode": mode, "rate_hz": rate_hz, "step_mps": 1.0,
               "sine_amplitude_mps": program.sine_amplitude_mps}
    figures.update(response_figures(traces, program))
    if plot_path is not None:
        plot_steps(Path(plot_path), traces, program, f"bench vehicle: {vehicle} over {link} ({mode})")
        figures["plot_png"] = str(plot_path)
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in figures.items()}


def run(options: BenchOptions) -> dict:
    """`zenflock bench vehicle [--vehicle quadrotor|point] [--link zenoh|mavlink] [--quick]`."""
    return bench_vehicle(options.vehicle, options.link, quick=options.quick, plot_path=options.plot_path)
