"""docs/reproduction.md's seed-by-seed tables of the grids are what the committed runs hold: each
cell is the run's metrics.csv read directly, and the summary's tests are over the right runs."""

import csv
from itertools import permutations
from pathlib import Path

import numpy as np
import pytest
import tomllib
from scipy.stats import spearmanr, wilcoxon

from helpers import load_script

REPRODUCTION = Path(__file__).resolve().parents[2] / "results" / "reproduction"
GRIDS = {  # folder: its conditions, as named in the table and in the run folders
    "walker2d-main": {"EtE": "EtE", "StS": "StS", "StS*": "StS-star"},
    "walker2d-pairs": {c: c.replace("*", "-star") for c in ("AE", "AE*", "AE-FM", "AE-FM*", "FStS", "FStS*")},
    "halfcheetah": {"EtE": "EtE", "StS*": "StS-star"},
    "racecar": {"EtE": "EtE", "StS*": "StS-star"},
    "bipedal-hardcore": {"EtE": "EtE", "StS*": "StS-star"},
    "racecar-running": {"StS*": "StS-star"},
}
BUDGETS = {  # docs/reproduction.md
    "walker2d-main": 2_000_000, "walker2d-pairs": 600_000, "halfcheetah": 1_000_000, "racecar": 1_000_000,
    "bipedal-hardcore": 1_000_000, "racecar-running": 1_000_000,
}
EARLY = 600_000  # the Walker2D treatment grid's budget, a standing the Walker2D grids past it report
MIN_RANKED = 3  # runs: fewer get no Spearman's ρ


def read(path: Path) -> list[dict]:
    return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(path.open())]


def first_config(grid: str) -> dict:
    """The config.toml of the grid's first run: a grid's runs share their environment and [eval]."""
    return tomllib.loads(sorted((REPRODUCTION / grid).glob("*/config.toml"))[0].read_text())


def env_of(grid: str) -> str:
    return first_config(grid)["run"]["env"]


def went_past_early(grid: str) -> bool:
    return env_of(grid) == "walker2d" and BUDGETS[grid] > EARLY


def committed(grid: str) -> dict[str, dict[int, list[dict]]]:
    """The grid's runs' metrics by condition and seed, for the conditions it holds."""
    runs = {}
    for condition, slug in GRIDS[grid].items():
        paths = sorted((REPRODUCTION / grid).glob(f"{env_of(grid)}-{slug}-s[0-9]*/metrics.csv"))
        if paths:
            runs[condition] = {int(p.parent.name.rpartition("-s")[2]): read(p) for p in paths}
    return runs


def grid_folder(grid: str) -> Path:
    folder = REPRODUCTION / grid
    if not folder.is_dir():
        pytest.skip(f"{grid} is not committed")
    return folder


def spearman_p(x: list[float], y: list[float]) -> float:
    """Spearman's two-sided p: scipy's t approximation from 8 runs on, else the share of all
    pairings of y with x whose |ρ| reaches the observed one."""
    rho = spearmanr(x, y).statistic
    if len(x) > 7:
        return spearmanr(x, y).pvalue
    every = [abs(spearmanr(x, list(z)).statistic) for z in permutations(y)]
    return float(np.mean(np.array(every) >= abs(rho) - 1e-12))


def test_spearmans_p_on_few_runs_counts_the_pairings():
    script = load_script(REPRODUCTION / "seeds.py")
    assert script.spearman([1, 2, 3, 4, 5], [2, 4, 8, 16, 32]) == pytest.approx((1.0, 2 / 120))
    rng = np.random.default_rng(0)
    for n in (4, 6, 7, 9, 12):
        x, y = rng.normal(size=n).tolist(), rng.normal(size=n).tolist()
        rho, p = script.spearman(x, y)
        assert rho == pytest.approx(spearmanr(x, y).statistic) and p == pytest.approx(spearman_p(x, y))


def at(metrics: list[dict], steps: float, column: str) -> float:
    return next(r[column] for r in metrics if r["steps"] >= steps)


@pytest.mark.parametrize("grid", GRIDS)
def test_each_seed_has_a_row_with_each_runs_own_numbers(grid):
    folder = grid_folder(grid)
    script = load_script(REPRODUCTION / "seeds.py")
    runs = committed(grid)
    early = went_past_early(grid)
    settings = first_config(grid)["eval"]
    lines = script.table(script.grid_runs(folder))
    best = "best at the end (at 600,000)" if early else "best at the end"
    first = next(iter(runs))
    assert lines[0].startswith(f"| seed | {first.replace('*', chr(92) + '*')}: {best} | episode length | ")
    seeds = sorted({s for by_seed in runs.values() for s in by_seed})
    assert [int(line.split("|")[1]) for line in lines[2:]] == seeds
    for line in lines[2:]:
        cells = iter(cell.strip() for cell in line.strip("| ").split("|"))
        seed = int(next(cells))
        for condition, by_seed in runs.items():
            found, episode = next(cells), next(cells)
            error = next(cells) if condition != "EtE" else None
            metrics = by_seed.get(seed)
            if metrics is None:
                assert found == episode == "" and error in ("", None)
                continue
            expected = f"{metrics[-1]['best_post_fitness']:.1f}"
            if early:
                expected += f" ({at(metrics, EARLY, 'best_post_fitness'):.1f})"
            assert found == expected
            last = metrics[-max(2, round(0.1 * len(metrics))) - 1:]
            per_generation = np.diff([r["steps_post"] for r in last]) / settings["post_episodes"]
            assert 0 < float(episode) <= settings["max_steps"] and episode == f"{per_generation.mean():.0f}"
            if error is not None:
                assert error == f"{metrics[-1]['feature_mse_policy']:.3g}"


@pytest.mark.parametrize("grid", GRIDS)
def test_the_summary_tests_each_extractors_error_over_its_own_runs(grid):
    folder = grid_folder(grid)
    script = load_script(REPRODUCTION / "seeds.py")
    summary = script.summary(script.grid_runs(folder))
    runs = committed(grid)
    every = [m for by_seed in runs.values() for m in by_seed.values()]
    early = went_past_early(grid)
    rising = sum(m[-1]["best_post_fitness"] > at(m, 0.75 * BUDGETS[grid], "best_post_fitness") for m in every)
    assert summary[0].startswith(f"- The best fitness still rose in the last quarter of the budget in {rising} of {len(every)} ")
    ranked = len(every) >= MIN_RANKED
    if ranked:
        assert summary[1].startswith(f"- Spearman's ρ over the {len(every)} runs, ")
        assert ("best at 600,000 steps against best at the end" in summary[1]) == early
    lines = iter(summary[1 + ranked:])
    for condition, by_seed in runs.items():
        group = list(by_seed.values())
        if condition == "EtE" or len(group) < (MIN_RANKED if condition.endswith("*") else 2):
            continue
        finals = [m[-1]["best_post_fitness"] for m in group]
        after = np.array([m[-1]["feature_mse_policy"] for m in group])
        line = next(lines)
        assert line.startswith(f"- {condition.replace('*', chr(92) + '*')}'s ")
        if condition.endswith("*"):
            rho, p = spearmanr(after, finals).statistic, spearman_p(after, finals)
            assert line.endswith(f"over its {len(group)} runs: Spearman's ρ {rho:+.2f} (p = {p:.2g})")
            continue
        before = np.array([at(m, EARLY if early else 0, "feature_mse_policy") for m in group])
        assert f"at {'600,000 steps' if early else 'the start'} and at the end" in line
        assert line.endswith(
            f"larger at the end in {(after > before).sum()} of {len(group)} runs "
            f"(Wilcoxon signed-rank, p = {wilcoxon(after, before).pvalue:.2g})"
        )
    assert next(lines, None) is None
