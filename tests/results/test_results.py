"""Everything under results/ is reproducible, not just stored: the first generations of one run of
each committed grid, trained again from its own config.toml by today's code, give its committed
metrics.csv bit for bit (time columns dropped). The run trains with the floating-point kernels it
was trained with (evofeat.rundir.kernels): natively where they are this machine's, forced where
this machine has more (an AVX2 run on an AVX-512 machine), skipped where it has fewer."""

import json
from pathlib import Path

import pytest

from evofeat.rundir.kernels import cpu_kernels, kernels_env
from evofeat.rundir.records import RECORDS_FILE
from evofeat.rundir.store import RunStore
from helpers import CLOCK_COLUMNS, evofeat

RESULTS = Path(__file__).resolve().parents[2] / "results"
GENERATIONS = 3
KERNELS = ("torch_cpu_capability", "openblas_kernel")
# results/figure3-small predates the kernels' record. These are its machine's: its runs were
# recomputed bit for bit natively on AVX2, OpenBLAS Haswell machines (2026-12-19 to 2026-12-22),
# and on an AVX-512 one forced to these kernels, but not natively (docs/reproduction.md#status).
UNRECORDED = {"torch_cpu_capability": "AVX2", "openblas_kernel": "Haswell"}


def recorded_kernels(run: Path) -> dict:
    """The kernels of the process that started the run, and the limits it ran under (none before
    the record kept them), from its record."""
    path = run / RECORDS_FILE
    first = json.loads(path.read_text().splitlines()[0]) if path.exists() else {}
    kernels = {k: first[k] for k in KERNELS} if all(k in first for k in KERNELS) else UNRECORDED
    return {**kernels, "kernel_limits": first.get("kernel_limits", {})}


def first_run_of_each_grid() -> list[Path]:
    """Per grid, its first run of this machine's own kernels, else its first run whose kernels this
    machine can be made to use, else its first run (skipped): a grid that went on across machines
    holds runs of each machine's kernels."""
    here = cpu_kernels()

    def how_far(run: Path) -> int:
        env = kernels_env(recorded_kernels(run), here)
        return 0 if env == {} else 1 if env is not None else 2

    grids = sorted({config.parent.parent for config in RESULTS.glob("**/config.toml")})
    return [min(sorted(p.parent for p in grid.glob("*/config.toml")), key=how_far) for grid in grids]


def without_clock(rows, columns):
    """The rows' `columns` but the clock ones, NaN (EtE's extractor MSE) as a string so it equals itself."""
    return [{k: "nan" if row[k] != row[k] else row[k] for k in columns if k not in CLOCK_COLUMNS} for row in rows]


@pytest.mark.parametrize("run", first_run_of_each_grid(), ids=lambda p: str(p.relative_to(RESULTS)))
def test_committed_run_is_recomputed_by_todays_code(tmp_path, run):
    recorded, here = recorded_kernels(run), cpu_kernels()
    env = kernels_env(recorded, here)
    if env is None:
        pytest.skip(f"{run.name} was trained with kernels {recorded} that this machine ({here}) cannot run")
    committed = RunStore(run).read_metrics()[:GENERATIONS]
    budget = int(committed[-1]["steps"])
    result = evofeat("train", run / "config.toml", "--steps", budget, "--backend", "serial", "--out", tmp_path, env=env)
    assert result.returncode == 0, result.stderr
    again = RunStore(tmp_path / run.name)
    first = json.loads((again.path / RECORDS_FILE).read_text().splitlines()[0])
    assert {k: first[k] for k in KERNELS} == {k: recorded[k] for k in KERNELS}, f"the forcing {env} did not take"
    assert recorded["kernel_limits"].items() <= first["kernel_limits"].items()
    # the committed file's columns: a column added since (feature_drift) was not computed then
    columns = (run / "metrics.csv").read_text().partition("\n")[0].split(",")
    assert without_clock(again.read_metrics(), columns) == without_clock(committed, columns)


def runs_taken_further() -> list[tuple[Path, Path]]:
    """Pairs of committed runs, the same run at two budgets (a grid taken further into a folder of
    its own, as walker2d-main-1e7 takes walker2d-main): the same run name and the same settings
    but run.steps and run.out, the smaller budget first."""
    from evofeat.config import load_config

    def settings(run: Path) -> str:
        config = load_config(run / "config.toml")
        return config.model_copy(update={"run": config.run.model_copy(update={"steps": 0, "out": ""})}).model_dump_json()

    runs = sorted(config.parent for config in RESULTS.glob("**/config.toml"))
    by_name: dict[str, list[Path]] = {}
    for run in runs:
        by_name.setdefault(run.name, []).append(run)
    pairs = []
    for same_name in by_name.values():
        for i, a in enumerate(same_name):
            for b in same_name[i + 1 :]:
                budgets = [load_config(r / "config.toml").run.steps for r in (a, b)]
                if budgets[0] != budgets[1] and settings(a) == settings(b):
                    pairs.append((a, b) if budgets[0] < budgets[1] else (b, a))
    return pairs


@pytest.mark.parametrize(
    ("shorter", "longer"), runs_taken_further(), ids=lambda p: str(p.relative_to(RESULTS)) if isinstance(p, Path) else p
)
def test_a_run_taken_further_keeps_its_committed_rows(shorter, longer):
    """Part 3 of the reproduction goes on from the committed runs: the longer run, read at the
    shorter one's budget (rundir.runs.as_of, what `report --claims --at` reads), is the committed
    shorter run row for row, clock columns aside."""
    from evofeat.rundir.runs import as_of, read_run

    short, long = read_run(shorter), read_run(longer)
    read = as_of(long, short.config.run.steps)
    columns = list(short.metrics[0])
    assert without_clock(read.metrics, columns) == without_clock(short.metrics, columns)
