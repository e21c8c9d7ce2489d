"""benchmarks/grid_rates.py: a grid's steps/s over whole runs and over their last generations, and
the table docs/benchmarks.md#in-the-grids-runs quotes from the committed grids."""

from pathlib import Path

from helpers import load_script

ROOT = Path(__file__).resolve().parents[2]
grid_rates = load_script(ROOT / "benchmarks" / "grid_rates.py")


def row(steps_es: int, steps_post: int, steps_features: int, wall_time: float) -> dict[str, float]:
    return {"steps_es": steps_es, "steps_post": steps_post, "steps_features": steps_features, "wall_time": wall_time}


def test_the_rates_count_every_step_over_the_whole_run_and_over_its_last_generations():
    # 10 generations: a slow start (a random dataset's steps in the first), then 100 steps/s
    rows = [row(100, 10, 1000, 20.0)] + [row(100 + 90 * g, 10 + 10 * g, 1000, 20.0 + g) for g in range(1, 10)]
    whole, late = grid_rates.rates(rows, 0.1)
    assert whole == (100 + 810 + 100 + 1000) / 29.0
    assert late == 100.0  # generations 9 to 10: 90 + 10 steps in 1 s
    assert grid_rates.rates(rows, 0.5)[1] == 100.0


def test_the_benchmarks_page_quotes_the_committed_grids_rates():
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    for grid in ("walker2d-main", "halfcheetah"):
        for line in grid_rates.table(ROOT / "results" / "reproduction" / grid, 0.1)[2:]:
            quoted = line.replace("| StS* |", "| StS\\* |").replace("| ", f"| {grid} | ", 1)
            assert quoted in page, quoted
