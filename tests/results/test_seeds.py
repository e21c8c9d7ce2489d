"""docs/reproduction.md's seed-by-seed table of the main grid is what the committed runs hold: each
cell is the run's metrics.csv read directly, and the summary's paired test is over the StS runs."""

import csv
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import wilcoxon

from helpers import load_script

MAIN = Path(__file__).resolve().parents[2] / "results" / "reproduction" / "walker2d-main"
CONDITIONS = {"EtE": "EtE", "StS": "StS", "StS*": "StS-star"}

pytestmark = pytest.mark.skipif(not MAIN.is_dir(), reason="the main grid is not committed")


def read(path: Path) -> list[dict]:
    return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(path.open())]


def rows(condition: str, seed: int) -> list[dict] | None:
    path = MAIN / f"walker2d-{CONDITIONS[condition]}-s{seed}" / "metrics.csv"
    return read(path) if path.exists() else None


def test_each_seed_has_a_row_with_each_runs_own_numbers():
    script = load_script(MAIN.parent / "seeds.py")
    lines = script.table(script.walker_runs(MAIN))
    assert lines[0].startswith("| seed | EtE: best at the end (at 600,000) | episode length | StS: ")
    seeds = sorted({int(p.parent.name.rpartition("-s")[2]) for p in MAIN.glob("walker2d-*/metrics.csv")})
    assert [int(line.split("|")[1]) for line in lines[2:]] == seeds
    for line in lines[2:]:
        cells = [cell.strip() for cell in line.strip("| ").split("|")]
        for i, condition in enumerate(CONDITIONS):
            found, episode = cells[1 + 2 * i], cells[2 + 2 * i]
            metrics = rows(condition, int(cells[0]))
            if metrics is None:
                assert found == episode == ""
                continue
            early = next(r["best_post_fitness"] for r in metrics if r["steps"] >= 600_000)
            assert found == f"{metrics[-1]['best_post_fitness']:.1f} ({early:.1f})"
            last = metrics[-max(2, round(0.1 * len(metrics))) - 1:]
            per_generation = np.diff([r["steps_post"] for r in last]) / 3  # the authors' 3 post-evaluation episodes
            assert 0 < float(episode) <= 1000 and episode == f"{per_generation.mean():.0f}"


def test_the_frozen_extractors_error_growth_is_tested_paired_over_every_sts_run():
    script = load_script(MAIN.parent / "seeds.py")
    summary = script.summary(script.walker_runs(MAIN))
    runs = sorted(MAIN.glob("walker2d-*/metrics.csv"))
    rising = 0
    for path in runs:
        metrics = read(path)
        rising += metrics[-1]["best_post_fitness"] > next(r["best_post_fitness"] for r in metrics if r["steps"] >= 1_500_000)
    assert summary[0].startswith(f"- The best fitness still rose in the last quarter of the budget in {rising} of {len(runs)} ")
    assert summary[1].startswith(f"- Spearman's ρ over the {len(runs)} runs")
    frozen = [m for m in (rows("StS", s) for s in range(1, 11)) if m is not None]
    before = np.array([next(r["feature_mse_policy"] for r in m if r["steps"] >= 600_000) for m in frozen])
    after = np.array([m[-1]["feature_mse_policy"] for m in frozen])
    assert summary[2].endswith(
        f"larger at the end in {(after > before).sum()} of {len(frozen)} runs "
        f"(Wilcoxon signed-rank, p = {wilcoxon(after, before).pvalue:.2g})"
    )
