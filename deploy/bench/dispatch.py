"""`zenflock bench NAME` picks the bench module of that name once and runs it with the CLI's options."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

from deploy.user_errors import UsageError

BENCHES = ("scale", "transport", "qp", "formation", "perception", "soak", "faults", "mpc", "flocking", "vehicle",
           "hosts", "family", "liveliness")


@dataclass(frozen=True)
class BenchOptions:
    """The CLI's options; the realtime benches (scale, soak) use them, the others run at their defaults."""

    agents: int | None = None  # None: the bench's own default (scale 100, soak 20, faults the scenario's 7)
    per_process: int = 1
    duration_s: float | None = None  # None: the bench's own default (scale 20 s, soak 1800 s, faults 30 s per run)
    agent_nice: int | None = None  # None: the bench's own default
    quick: bool = False  # faults: one seed, the clean point and 60 % bursty loss; vehicle: a shorter program
    vehicle: str = "quadrotor"  # vehicle: the vehicle kind flown
    link: str = "zenoh"  # vehicle: zenoh (world process, lockstep) | mavlink (world process, realtime)
    plot_path: Path | None = None  # vehicle: where the step-response PNG goes
    secure: bool = False  # transport: plain vs secure router; scale: the agents on a secure run
    start: str = "perturbed"  # scale: perturbed | random | both
    source: str | None = None  # perception: a video file through the camera link ("rendered": its own frames)
    mode: str | None = None  # family, scale: realtime (None: the default) | lockstep
    repeat: int = 1  # scale: runs of the same bench (figures: min / median / max)
    view: bool = False  # scale: with the live view (`run --view`) fed the run


def run_bench(name: str, *, agents: int | None = None, per_process: int = 1, duration_s: float | None = None,
              agent_nice: int | None = None, quick: bool = False, vehicle: str = "quadrotor", link: str = "zenoh",
              plot_path: Path | None = None, secure: bool = False, start: str = "perturbed",
              source: str | None = None, mode: str | None = None, view: bool = False, repeat: int = 1) -> dict:
    """The figures of bench `name` (deploy/bench/<name>.py's run); an unknown name is a UsageError listing BENCHES."""
    if name not in BENCHES:
        raise UsageError(f"unknown bench {name!r}; try: {', '.join(BENCHES)}")
    module = importlib.import_module(f"deploy.bench.{name}")  # imported only when asked: mujoco, casadi, zenoh
    return module.run(BenchOptions(agents=agents, per_process=per_process, duration_s=duration_s,
                                   agent_nice=agent_nice, quick=quick, vehicle=vehicle, link=link,
                                   plot_path=plot_path, secure=secure, start=start, source=source, mode=mode,
                                   view=view, repeat=repeat))


def print_figures(name: str, figures: dict, json_path: Path | None = None) -> None:
    """A bench's figures as tables on the terminal (a list of rows becomes its own table), and as JSON at json_path."""
    import json
    from rich.console import Console
    from rich.table import Table
    table = Table(title=f"bench {name}")
    table.add_column("figure")
    table.add_column("value")
    rows = {key: value for key, value in figures.items() if isinstance(value, list) and value
            and all(isinstance(r, dict) for r in value)}  # a bench's own table (family: one row per member)
    for key, value in rows.items():
        rows_table = Table(title=f"bench {name}: {key}")
        for column in value[0]:
            rows_table.add_column(column)
        for r in value:
            rows_table.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()))
        Console().print(rows_table)
    for key, value in figures.items():
        if key not in rows:
            table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
    Console().print(table)
    if json_path is not None:
        json_path.write_text(json.dumps(figures, indent=2) + "\n")
