"""A 4-run walker2d grid, (a) one run after the other with W workers each, against (b) W runs at once
with one worker each (`experiment --parallel-runs`). Not a test: prints numbers, asserts nothing.

For StS* on the paper's continual schedule (a 1000-episode buffer, 10 epochs each generation) the
workers of (a) sit idle while the driver trains the extractor, which (b) fills with another run;
for EtE the ratio shows how much of the generation barrier's tail is left. Both arms run in this
invocation on the same cores, so their ratio is meaningful on a noisy machine.

    python benchmarks/grid.py --conditions EtE,StS* --workers 2
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SETTINGS = {
    "EtE": {"steps": 100_000},
    # the paper's continual schedule; a short pre-training, which both arms pay alike
    "StS*": {"steps": 25_000, "features": {"random_episodes": 1000, "pretrain_epochs": 2, "continual_epochs": 10}},
}


def grid_file(folder: Path, condition: str, seeds: int) -> Path:
    chosen = SETTINGS[condition]
    lines = ["[run]", 'env = "walker2d"', f'condition = "{condition}"', f"steps = {chosen['steps']}"]
    for section, values in chosen.items():
        if isinstance(values, dict):
            lines.append(f"[{section}]")
            lines.extend(f"{key} = {value}" for key, value in values.items())
    lines += ["[experiment]", f'seeds = "1-{seeds}"']
    path = folder / f"{condition.replace('*', '-star')}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def total_steps(out: Path) -> int:
    total = 0
    for metrics in out.glob("*/metrics.csv"):
        with open(metrics, newline="") as fh:
            rows = list(csv.DictReader(fh))
        total += int(float(rows[-1]["steps"]))
    return total


def timed(command: list[str], out: Path) -> tuple[float, int]:
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start, total_steps(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conditions", default="EtE,StS*")
    parser.add_argument("--workers", type=int, default=2, help="cores to use: W")
    parser.add_argument("--seeds", type=int, default=4, help="runs in the grid")
    args = parser.parse_args()
    evofeat = str(Path(sys.executable).with_name("evofeat"))
    w = args.workers
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for condition in args.conditions.split(","):
            grid = grid_file(root, condition, args.seeds)
            arms = {
                f"(a) sequential, {w} workers per run": ["--workers", str(w)],
                f"(b) {w} runs at once, 1 worker each": ["--parallel-runs", str(w), "--workers-per-run", "1"],
            }
            rates = []
            for name, flags in arms.items():
                out = root / f"{grid.stem}-{len(rates)}"
                seconds, steps = timed([evofeat, "experiment", str(grid), "--out", str(out), *flags], out)
                rates.append(steps / seconds)
                print(f"{condition:5s} {name:38s} {steps:9,d} steps in {seconds:7.1f} s: {rates[-1]:8,.0f} steps/s", flush=True)
            print(f"{condition:5s} (b) / (a) = {rates[1] / rates[0]:.2f}", flush=True)


if __name__ == "__main__":
    main()
