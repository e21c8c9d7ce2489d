"""The cost table of docs/estimates.md: what `evofeat experiment PRESET --dry-run` prints for each
preset, as one markdown table (the same estimates: evofeat.console.estimate.grid_estimates). They come from a
few seconds of measurement, so the machine's load goes into them: the header says what it was.

    python benchmarks/estimates.py                      # the paper's presets, workers: one per core
    python benchmarks/estimates.py presets/paper/walker2d.toml --workers 8
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
from pathlib import Path

from evofeat.config import PRESETS_DIR
from evofeat.console.estimate import grid_estimates
from evofeat.experiments.grid import load_experiment, run_configs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("presets", nargs="*", help="experiment files or presets (default: presets/paper/*.toml)")
    parser.add_argument("--workers", type=int, default=None, help="workers of each run (default: one per core)")
    args = parser.parse_args()
    presets = args.presets or [f"presets/paper/{p.name}" for p in sorted((PRESETS_DIR / "paper").glob("*.toml"))]
    overrides = {("parallel", "workers"): args.workers} if args.workers else {}
    workers = args.workers or os.cpu_count()
    print(
        f"Measured {datetime.date.today().isoformat()} on {platform.node() or 'this machine'} "
        f"({os.cpu_count()} cores, {workers} worker(s) per run, load average {os.getloadavg()[0]:.1f} at the start) "
        "with `python benchmarks/estimates.py" + (f" --workers {args.workers}" if args.workers else "") + "`.\n"
    )
    print("| preset | env | condition | seeds | budget (steps) | generations | wall time per run (h) | core-hours (all seeds) |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    total = 0.0
    for preset in presets:
        base, grid = load_experiment(preset, None, None, overrides)
        for (env, condition), cost in grid_estimates(run_configs(base, grid, Path(base.run.out))).items():
            hours = cost.core_hours * len(grid.seeds)
            total += hours
            print(
                f"| {preset} | {env} | {condition} | {len(grid.seeds)} | {cost.budget:,} | {cost.generations:,} | "
                f"{cost.wall_s / 3600:,.1f} | {hours:,.0f} |"
            )
    print(f"\nAll presets together: {total:,.0f} core-hours.")


if __name__ == "__main__":
    main()
