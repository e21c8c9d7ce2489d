"""The wall time of each grid folder on the machines that ran it, for docs/reproduction.md's status
table: how many finished runs it holds, which commit and torch kernels trained them, their summed
run time, and per day the span from the first run's start to the last run's end (runs go two at a
time, so a day's span is about half its sum).

    python results/reproduction/walltimes.py results/reproduction/treatments

A run's start is the time of its records.jsonl's first line, its length the last wall_time of its
metrics.csv (a resumed run's wall_time goes on from its checkpoint, so it is still the run's own).
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from datetime import datetime, timedelta
from pathlib import Path

from evofeat.rundir.records import RECORDS_FILE
from evofeat.rundir.runs import read_run
from evofeat.rundir.store import RunStore


def run_record(run: Path) -> tuple[datetime, float, str]:
    """When the run started, how many seconds it trained, and the commit and torch kernels of the
    process that trained it."""
    first = json.loads((run / RECORDS_FILE).read_text().splitlines()[0])
    start = datetime.strptime(first["time"], "%Y-%m-%dT%H:%M:%S%z")
    made = f"{(first.get('git_commit') or '?')[:7]} {first.get('torch_cpu_capability', '?')}"
    return start, float(RunStore(run).read_metrics()[-1]["wall_time"]), made


def spans(times: list[tuple[datetime, float]]) -> str:
    """First start to last end, per day: a grid goes on across machines, a day's span is one's."""
    days: dict[str, list[tuple[datetime, float]]] = {}
    for start, seconds in times:
        days.setdefault(f"{start:%Y-%m-%d}", []).append((start, seconds))
    parts = []
    for day, runs in sorted(days.items()):
        first = min(start for start, _ in runs)
        last = max(start + timedelta(seconds=seconds) for start, seconds in runs)
        parts.append(f"{day} {first:%H:%M}–{last:%H:%M} ({(last - first).total_seconds() / 60:.1f} min)")
    return "; ".join(parts)


def folder_line(folder: Path) -> str | None:
    runs = [c.parent for c in sorted(folder.glob("*/config.toml")) if read_run(c.parent).finished]
    if not runs:
        return None
    records = [run_record(run) for run in runs]
    made = Counter(what for _, _, what in records)
    total = sum(seconds for _, seconds, _ in records)
    by = ", ".join(f"{what} ({n})" for what, n in sorted(made.items()))
    return f"| {folder.name} | {len(runs)} | {by} | {total / 60:.1f} run-min | {spans([r[:2] for r in records])} |"


def table(root: Path) -> str:
    """One line per grid folder under `root` that holds a finished run."""
    lines = ["| folder | runs finished | commit, torch kernels (runs) | sum of run times | span per day |"]
    lines.append("|---|---|---|---|---|")
    lines += [line for folder in sorted(p for p in root.iterdir() if p.is_dir()) if (line := folder_line(folder))]
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "treatments")))
