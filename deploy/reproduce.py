"""`zenflock reproduce`: named paper reproductions in the batch simulator, their result.json, plots and table."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from deploy.reproductions import ibvr, poster, poster_live, tron, tron_live
from deploy.reproductions.result_json import json_safe

REPRODUCTIONS: dict[str, Callable[[Path, int | None, bool], dict]] = {
    "tron-fig11a": tron.tron_fig11a,
    "tron-fig11b": tron.tron_fig11b,
    "tron-fig11c": tron.tron_fig11c,
    "tron-rotation": tron.tron_rotation,
    "tron-localization": tron.tron_localization,
    "tron-exp": tron.tron_exp,
    "poster-kcf": poster.poster_kcf,
    "poster-flocking": poster.poster_flocking,
    "ibvr-triangle": ibvr.ibvr_triangle,
    "ibvr-distance": ibvr.ibvr_distance,
}


def list_reproductions() -> list[tuple[str, str]]:
    """(name, one-line description) of every reproduction, in a stable order."""
    return [(name, (function.__doc__ or "").strip().splitlines()[0]) for name, function in REPRODUCTIONS.items()]


LIVE = {**{name: tron_live.run_live for name in tron_live.CASES},
        "poster-kcf": lambda name, out_dir, quick: poster_live.run_live(out_dir, quick)}


def run_reproduction(name: str, out_dir: Path, seeds: int | None, quick: bool = False, live: bool = False) -> dict:
    """Run one reproduction: writes out_dir/result.json (name, metrics, paper, notes, plots) and PNGs; returns the dict.

    seeds is the number of random runs (random starts, Monte Carlo runs) where the reproduction has them; None
    uses the reproduction's default. `quick`: a small size (fewer iterations or steps) that shows the reproduction
    runs and writes everything, not the paper's figures (poster-kcf has no quick size). `live` (tron-rotation,
    tron-localization, poster-kcf): the same case also runs through the runtime in out_dir/live
    (deploy/reproductions/tron_live.py, poster_live.py):
    result.json gains `live` (its metrics, under the batch names) and `live_notes`.
    Raises ValueError for an unknown name, seeds < 1, or live for a reproduction without a live form.
    """
    if name not in REPRODUCTIONS:
        raise ValueError(f"unknown reproduction {name!r}: expected one of {', '.join(REPRODUCTIONS)}")
    if seeds is not None and seeds < 1:
        raise ValueError(f"seeds must be >= 1: got {seeds}")
    if live and name not in LIVE:
        raise ValueError(f"--live is for {', '.join(LIVE)}: {name} runs in the batch simulator only")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    outcome = REPRODUCTIONS[name](out_dir, seeds, quick)
    running = LIVE[name](name, out_dir / "live", quick) if live else None
    result = {
        "name": name,
        "description": dict(list_reproductions())[name],
        "metrics": outcome["metrics"],
        "paper": outcome.get("paper", {}),
        "notes": outcome.get("notes", "") + (" [--quick: a small size, not the paper's]" if quick else ""),
        "plots": sorted(path.name for path in out_dir.glob("*.png")) + [f"live/{p}" for p in (running or {}).get("plots", [])],
    }
    if running:
        result["live"], result["live_notes"] = running["metrics"], running["notes"]
    result = json_safe(result)
    (out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return ", ".join(_cell(v) for v in value)
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_cell(v)}" for k, v in value.items())
    return str(value)


def format_table(result: dict):
    """result dict -> rich Table with one row per metric: ours beside the paper's figure under the same key; with a
    `live` block, columns batch, live and paper (a key only one of them has shows "-" in the others)."""
    from rich.table import Table

    live = result.get("live")
    caption = result.get("notes") or ""
    if live is not None:
        caption = f"batch: {caption}\nlive: {result.get('live_notes', '')}"
    table = Table(title=f"{result['name']}: {result.get('description', '')}", caption=caption or None)
    table.add_column("metric")
    columns = [result["metrics"]] if live is None else [result["metrics"], live]
    for header in (["ours"] if live is None else ["batch", "live"]):
        table.add_column(header, justify="right")
    paper = result.get("paper", {})
    table.add_column("paper", justify="right")
    keys = list(dict.fromkeys([k for column in columns for k in column] + list(paper)))
    for key in keys:
        table.add_row(key, *(_cell(column[key]) if key in column else "-" for column in columns), _cell(paper.get(key)))
    return table


def reproduce_verb(name: str | None, out: Path | None, seeds: int | None, quick: bool, live: bool,
                   list_only: bool) -> None:
    """`zenflock reproduce`: list the reproductions, or run one (the carrying ones as processes) and print its table."""
    from rich.console import Console
    from deploy.carry.launch import CARRY_REPRODUCTIONS
    from deploy.user_errors import UsageError
    names = dict(list_reproductions())
    names.update(CARRY_REPRODUCTIONS)
    if list_only or name is None:
        for n, text in names.items():
            print(f"{n:20s} {text}")
        return
    if name not in names:
        raise UsageError(f"unknown reproduction {name!r}; try: {', '.join(names)}")
    folder = out or Path("runs") / "reproduce" / name
    if name in CARRY_REPRODUCTIONS:  # real processes and MuJoCo, not the batch simulator: `zenflock carry --processes`
        if quick:
            raise UsageError(f"--quick is for the batch-simulator reproductions; for {name}: zenflock carry --duration")
        if live:
            raise UsageError(f"--live is for tron-rotation, tron-localization and poster-kcf: {name} runs as "
                             "processes already")
        from deploy.carry.processes import run_carry_processes
        result = run_carry_processes(name, folder)
    else:
        try:
            result = run_reproduction(name, folder, seeds, quick, live)
        except ValueError as exc:  # --seeds 0, --live for a batch-only reproduction
            raise UsageError(str(exc)) from None
    Console().print(format_table(result))
