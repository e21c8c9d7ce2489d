"""The wall time of each grid folder on the machine that ran it, for docs/reproduction.md's status
table: how many finished runs it holds, their summed run time, and the span from the first run's
start to the last run's end (runs go two at a time, so the span is about half the sum).

    python results/reproduction/walltimes.py results/reproduction/treatments

A run's start is the time of its records.jsonl's first line, its length the last wall_time of its
metrics.csv (a resumed run's wall_time goes on from its checkpoint, so it is still the run's own).
"""

from __future__ import annotations

import json
import sys
from datetime import datetime, timedelta
from pathlib import Path

from evofeat.rundir.records import RECORDS_FILE
from evofeat.rundir.runs import read_run
from evofeat.rundir.store import RunStore


def run_times(run: Path) -> tuple[datetime, float]:
    """When the run started, and how many seconds it trained."""
    first = json.loads((run / RECORDS_FILE).read_text().splitlines()[0])
    start = datetime.strptime(first["time"], "%Y-%m-%dT%H:%M:%S%z")
    return start, float(RunStore(run).read_metrics()[-1]["wall_time"])


def folder_line(folder: Path) -> str | None:
    runs = [c.parent for c in sorted(folder.glob("*/config.toml")) if read_run(c.parent).finished]
    if not runs:
        return None
    times = [run_times(run) for run in runs]
    first = min(start for start, _ in times)
    last = max(start + timedelta(seconds=seconds) for start, seconds in times)
    total = sum(seconds for _, seconds in times)
    return (
        f"| {folder.name} | {len(runs)} | {total / 60:.1f} run-min | {(last - first).total_seconds() / 60:.1f} min "
        f"({first:%Y-%m-%d %H:%M}–{last:%H:%M}) |"
    )


if __name__ == "__main__":
    root = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "treatments")
    print("| folder | runs finished | sum of run times | span |")
    print("|---|---|---|---|")
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        if line := folder_line(folder):
            print(line)
