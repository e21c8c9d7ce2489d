"""The wall time of each grid folder on the machines that ran it, for docs/reproduction.md's status
table: how many finished runs it holds, which commit and torch kernels trained them, their summed
run time, and per day the span from the first run's start to the last run's end (runs go two at a
time, so a day's span is about half its sum).

    python results/reproduction/walltimes.py results/reproduction/treatments

A run's length is the last wall_time of its metrics.csv (a resumed run's wall_time goes on from its
checkpoint, so it is still the run's own). Each line of its records.jsonl is a process that trained
it, from the time on that line; a line that names the generation it went on from (from_generation)
gives that process's share of the wall_time, from there to the next line's generation, so a run
resumed days later counts on each day for what it trained then. A run whose record lines predate
from_generation counts as one stretch from its first line.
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


def run_record(run: Path) -> tuple[list[tuple[datetime, float]], float, str]:
    """The stretches (start, seconds) its processes trained the run, how many seconds it trained
    in all, and the commit and torch kernels of the process that started it."""
    lines = [json.loads(line) for line in (run / RECORDS_FILE).read_text().splitlines()]
    starts = [datetime.strptime(line["time"], "%Y-%m-%dT%H:%M:%S%z") for line in lines]
    wall = [0.0] + [float(row["wall_time"]) for row in RunStore(run).read_metrics()]  # wall[g]: after generation g
    made = f"{(lines[0].get('git_commit') or '?')[:7]} {lines[0].get('torch_cpu_capability', '?')}"
    if not all("from_generation" in line for line in lines):
        return [(starts[0], wall[-1])], wall[-1], made
    ends = [line["from_generation"] for line in lines[1:]] + [len(wall) - 1]
    stretches = [(start, wall[end] - wall[line["from_generation"]]) for start, line, end in zip(starts, lines, ends)]
    return stretches, wall[-1], made


def spans(times: list[tuple[datetime, float]]) -> str:
    """First start to last end of the stretches (start, seconds), per day: a grid goes on across
    machines, a day's span is one's."""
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
    stretches = [stretch for run_stretches, _, _ in records for stretch in run_stretches]
    return f"| {folder.name} | {len(runs)} | {by} | {total / 60:.1f} run-min | {spans(stretches)} |"


def table(root: Path) -> str:
    """One line per grid folder under `root` that holds a finished run."""
    lines = ["| folder | runs finished | commit, torch kernels (runs) | sum of run times | span per day |"]
    lines.append("|---|---|---|---|---|")
    lines += [line for folder in sorted(p for p in root.iterdir() if p.is_dir()) if (line := folder_line(folder))]
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "treatments")))
