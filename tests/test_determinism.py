"""The same command gives the same numbers, whatever the worker count and the scheduling (issue 16).

With 2 workers, which worker runs which chunk changes from run to run; before episodes were made
independent of their environment's history, this changed returns in the 4th-5th significant digit
in 2 runs out of 4 of this very command (at 60,000 steps). The per-episode trace must agree too.
"""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # subprocesses or long runs: `make test-fast` leaves them out

EVOFEAT = Path(sys.executable).with_name("evofeat")  # the console script, as a user runs it
COMMAND = ["train", "--env", "walker2d", "--condition", "EtE", "--steps", "30000", "--seed", "5", "--set", "run.trace=true"]


def train(out: Path, workers: int) -> Path:
    done = subprocess.run(
        [str(EVOFEAT), *COMMAND, "--workers", str(workers), "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return out / "walker2d-EtE-s5"


def numbers(run: Path) -> tuple[list[dict[str, str]], dict[str, np.ndarray]]:
    with open(run / "metrics.csv", newline="") as fh:
        rows = [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]
    traces = {}
    for path in sorted((run / "trace").glob("gen-*.npz")):
        with np.load(path, allow_pickle=False) as data:
            traces.update({f"{path.stem}/{key}": data[key] for key in data.files})
    return rows, traces


def test_repeated_runs_with_two_workers_equal_the_one_worker_run(tmp_path):
    rows, traces = numbers(train(tmp_path / "w1", workers=1))
    assert len(rows) >= 8 and len(traces) == 6 * len(rows)
    for repeat in range(5):
        again_rows, again_traces = numbers(train(tmp_path / f"w2-{repeat}", workers=2))
        assert again_rows == rows, f"repeat {repeat}"
        assert again_traces.keys() == traces.keys()
        for key, value in traces.items():
            np.testing.assert_array_equal(again_traces[key], value, err_msg=f"repeat {repeat}: {key}")
