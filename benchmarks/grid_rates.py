"""A committed grid's steps per second by condition, over whole runs and over their last tenth (not a
test: prints numbers from metrics.csv files, runs nothing).

A short benchmark (condition_cost.py, 30,000 steps) is mostly a run's first minutes: the random
dataset, pre-training, and generations of 50-step episodes whose per-generation work (the feature
phase) weighs on few steps. A grid's runs spend most of their time later, on longer episodes. The
last tenth of each run's generations shows that regime: its steps (every environment step, as
condition_cost counts them) over its wall time. Runs of a grid shared the machine two at a time
and with whatever else ran then, so read medians.

    python benchmarks/grid_rates.py results/reproduction/walker2d-main
"""

from __future__ import annotations

import argparse
import statistics
from collections import defaultdict
from pathlib import Path

from evofeat.rundir.runs import read_run

COUNTERS = ("steps_es", "steps_post", "steps_features")


def rates(rows: list[dict[str, float]], tail: float) -> tuple[float, float]:
    """Steps/s over a run's metrics rows and over their last `tail`."""
    steps = [sum(int(row[k]) for k in COUNTERS) for row in rows]
    wall = [float(row["wall_time"]) for row in rows]
    first = min(int(len(rows) * (1 - tail)), len(rows) - 2)
    late = (steps[-1] - steps[first]) / (wall[-1] - wall[first])
    return steps[-1] / wall[-1], late


def table(folder: Path, tail: float) -> list[str]:
    """Markdown rows: per condition its finished runs, the median steps/s over whole runs and over
    their last `tail`, each over EtE's where the folder has EtE runs."""
    by_condition: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for config in sorted(folder.glob("*/config.toml")):
        run = read_run(config.parent)
        if run.finished:
            by_condition[run.config.run.condition].append(rates(run.metrics, tail))
    if not by_condition:
        raise SystemExit(f"{folder} holds no finished runs")
    median = {c: [statistics.median(r[i] for r in runs) for i in (0, 1)] for c, runs in by_condition.items()}
    lines = [
        f"| condition | runs | steps/s, whole runs | / EtE | steps/s, last {tail:.0%} | / EtE |",
        "|---|---|---|---|---|---|",
    ]
    for condition, runs in by_condition.items():
        cells = []
        for i, value in enumerate(median[condition]):
            ratio = f"{value / median['EtE'][i]:.2f}" if "EtE" in median else "-"
            cells += [f"{value:,.0f}", ratio]
        lines.append(f"| {condition} | {len(runs)} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path)
    parser.add_argument("--tail", type=float, default=0.1, help="the share of each run's last generations")
    args = parser.parse_args()
    print("\n".join(table(args.folder, args.tail)))


if __name__ == "__main__":
    main()
