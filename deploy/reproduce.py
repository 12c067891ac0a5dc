"""`zenflock reproduce`: named paper reproductions in the batch simulator, their result.json, plots and table."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

from deploy.reproductions import ibvr, poster, tron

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


def json_safe(value):
    """A result with NaN/inf as null and numpy scalars as Python numbers, ready for json.dumps."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return json_safe(value.item())
    return value


def run_reproduction(name: str, out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Run one reproduction: writes out_dir/result.json (name, metrics, paper, notes, plots) and PNGs; returns the dict.

    seeds is the number of random runs (random starts, Monte Carlo runs) where the reproduction has them; None
    uses the reproduction's default. `quick`: a small size (fewer iterations or steps) that shows the reproduction
    runs and writes everything, not the paper's figures (poster-kcf has no quick size). Raises ValueError for an unknown name or seeds < 1.
    """
    if name not in REPRODUCTIONS:
        raise ValueError(f"unknown reproduction {name!r}: expected one of {', '.join(REPRODUCTIONS)}")
    if seeds is not None and seeds < 1:
        raise ValueError(f"seeds must be >= 1: got {seeds}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    outcome = REPRODUCTIONS[name](out_dir, seeds, quick)
    result = json_safe({
        "name": name,
        "description": dict(list_reproductions())[name],
        "metrics": outcome["metrics"],
        "paper": outcome.get("paper", {}),
        "notes": outcome.get("notes", "") + (" [--quick: a small size, not the paper's]" if quick else ""),
        "plots": sorted(path.name for path in out_dir.glob("*.png")),
    })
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
    """result dict -> rich Table with one row per metric: ours beside the paper's figure under the same key."""
    from rich.table import Table

    table = Table(title=f"{result['name']}: {result.get('description', '')}", caption=result.get("notes") or None)
    table.add_column("metric")
    table.add_column("ours", justify="right")
    table.add_column("paper", justify="right")
    paper = result.get("paper", {})
    for key, value in result["metrics"].items():
        table.add_row(key, _cell(value), _cell(paper.get(key)))
    for key in paper:
        if key not in result["metrics"]:
            table.add_row(key, "-", _cell(paper[key]))
    return table
