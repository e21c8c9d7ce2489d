"""The wall time of each grid folder on the machines that ran it, for docs/reproduction.md's status
table: how many finished runs it holds, which commit and torch kernels trained them, their summed
run time, and per day the spans while one of its runs was training, with their total (runs go two
at a time, so that total is about half their sum).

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


GAP = timedelta(minutes=5)  # a pause longer than this (a machine's session ended) splits a day's spans


def spans(times: list[tuple[datetime, float]]) -> str:
    """Per day, the spans during which a run of the folder was training, from the stretches (start,
    seconds), and their total: a grid runs for a while in each of several sessions, and the time
    between them is not the grid's."""
    merged: list[list[datetime]] = []
    for start, seconds in sorted(times):
        end = start + timedelta(seconds=seconds)
        if merged and start <= merged[-1][1] + GAP and start.date() == merged[-1][0].date():
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    days: dict[str, list[list[datetime]]] = {}
    for span in merged:
        days.setdefault(f"{span[0]:%Y-%m-%d}", []).append(span)
    parts = []
    for day, day_spans in days.items():
        minutes = sum((end - start).total_seconds() for start, end in day_spans) / 60
        parts.append(f"{day} {', '.join(f'{start:%H:%M}–{end:%H:%M}' for start, end in day_spans)} ({minutes:.1f} min)")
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
    lines = ["| folder | runs finished | commit, torch kernels (runs) | sum of run times | training per day |"]
    lines.append("|---|---|---|---|---|")
    lines += [line for folder in sorted(p for p in root.iterdir() if p.is_dir()) if (line := folder_line(folder))]
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "treatments")))
