"""Everything under results/ is reproducible, not just stored: the first generations of one run of
each committed grid, trained again from its own config.toml by today's code, give its committed
metrics.csv bit for bit (time columns dropped)."""

import json
from pathlib import Path

import pytest

from evofeat.config import load_config
from evofeat.rundir.records import RECORDS_FILE, cpu_kernels
from evofeat.rundir.store import RunStore
from evofeat.training.trainer import Trainer
from helpers import CLOCK_COLUMNS

RESULTS = Path(__file__).resolve().parents[2] / "results"
GENERATIONS = 3


def recorded_kernels(run: Path) -> dict:
    """The processor and kernels of the process that trained the run, where its record says."""
    path = run / RECORDS_FILE
    if not path.exists():
        return {}
    first = json.loads(path.read_text().splitlines()[0])
    return {k: first[k] for k in cpu_kernels() if k in first}


def kernels_differ(run: Path) -> dict:
    """The recorded kernels that pick the run's bits and are not this machine's, as (then, here).
    torch's instruction set counts only for a run whose extractor trains with torch: with the
    numpy training every product is numpy's (OpenBLAS), and the raw × 5 runs of an AVX-512 machine
    and the main grid's of an AVX2 one agree bit for bit (docs/reproduction.md#status)."""
    here = cpu_kernels()
    config = load_config(run / "config.toml")
    uses_torch = config.run.condition != "EtE" and config.features.training == "torch"
    picking = {"openblas_kernel"} | ({"torch_cpu_capability"} if uses_torch else set())
    return {k: (v, here[k]) for k, v in recorded_kernels(run).items() if k in picking and v != here[k]}


def first_run_of_each_grid() -> list[Path]:
    """Per grid, its first run that this machine's kernels can recompute bit for bit, else its first
    run (skipped): a grid that went on across machines holds runs of each machine's kernels."""
    grids = sorted({config.parent.parent for config in RESULTS.glob("**/config.toml")})
    runs = [sorted(p.parent for p in grid.glob("*/config.toml")) for grid in grids]
    return [next((run for run in grid if not kernels_differ(run)), grid[0]) for grid in runs]


def without_clock(rows, columns):
    """The rows' `columns` but the clock ones, NaN (EtE's extractor MSE) as a string so it equals itself."""
    return [{k: "nan" if row[k] != row[k] else row[k] for k in columns if k not in CLOCK_COLUMNS} for row in rows]


@pytest.mark.parametrize("run", first_run_of_each_grid(), ids=lambda p: str(p.relative_to(RESULTS)))
def test_committed_run_is_recomputed_by_todays_code(tmp_path, run):
    different = kernels_differ(run)
    if different:
        pytest.skip(f"{run.name} was trained with other floating-point kernels ({different}): bits cannot agree")
    committed = RunStore(run).read_metrics()[:GENERATIONS]
    budget = int(committed[-1]["steps"])
    config = load_config(run / "config.toml", {("run", "steps"): budget, ("parallel", "backend"): "serial"})
    store = RunStore.create(tmp_path / run.name, config.resolved())
    Trainer(config, store).run()
    # the committed file's columns: a column added since (feature_drift) was not computed then
    columns = (run / "metrics.csv").read_text().partition("\n")[0].split(",")
    assert without_clock(store.read_metrics(), columns) == without_clock(committed, columns)
