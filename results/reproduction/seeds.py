"""A grid of one environment seed by seed (docs/reproduction.md): each run's final best fitness,
its best at the treatment grid's budget where a Walker2D run went further, how long the centroid's
episodes last at the end and the extractor's error on them, because the medians that the paper's
test compares hide what the runs do.

    python results/reproduction/seeds.py results/reproduction/walker2d-main
    python results/reproduction/seeds.py results/reproduction/walker2d-pairs
    python results/reproduction/seeds.py results/reproduction/halfcheetah   # or racecar

(refresh.py puts them into docs/reproduction.md.)

Below the table: whether the runs were still improving at the end, how well a Walker2D run's
standing at 600,000 steps predicts its end (Spearman's ρ over every run, where they went further),
whether the fitness goes with longer episodes, whether a continual run's final error goes with its
fitness, and whether each frozen extractor's error on the policy's data grows (Wilcoxon's
signed-rank test, paired by run, from 600,000 steps, or from the start in a 600,000-step grid, to
the end: claim (e) says it grows, which the end-of-budget comparison with the * twin does not test).
"""

from __future__ import annotations

import sys
from itertools import permutations
from pathlib import Path

import numpy as np
from scipy.stats import rankdata, spearmanr, wilcoxon

from evofeat.analysis.claims import markdown_escaped
from evofeat.analysis.report import analyse, value_at
from evofeat.config import Condition
from evofeat.rundir.runs import RunState

EARLY = 600_000  # the Walker2D treatment grid's budget: the main grid's StS and StS* seeds went on from it
END_SHARE = 0.1  # the last tenth of a run's generations, for its episodes' length
EXACT_UP_TO = 7  # runs; Spearman's p over all n! pairings up to here (5,040)
MIN_RANKED = 3  # runs; two give a ρ of ±1 whatever they hold, one none


def spearman(x: list[float], y: list[float]) -> tuple[float, float]:
    """Spearman's ρ and its two-sided p. On a pair of 5 runs, scipy's t approximation gives ρ = 1 a
    p of about 1e-24, where only 2 of the 5! pairings reach |ρ| = 1: up to EXACT_UP_TO runs the p
    counts the pairings of the ranks at least as extreme."""
    if len(x) > EXACT_UP_TO:
        found = spearmanr(x, y)
        return float(found.statistic), float(found.pvalue)
    a, b = rankdata(x) - (len(x) + 1) / 2, rankdata(y) - (len(y) + 1) / 2
    scale = np.sqrt((a @ a) * (b @ b))
    rho = a @ b / scale
    every = np.array(list(permutations(b))) @ a / scale
    return float(rho), float(np.mean(np.abs(every) >= abs(rho) - 1e-12))


def episode_length(run: RunState) -> float:
    """The centroid's mean post-evaluation episode length over the run's last tenth of generations."""
    rows = run.metrics[-max(2, round(END_SHARE * len(run.metrics))) - 1:]
    post = rows[-1]["steps_post"] - rows[0]["steps_post"]
    return post / ((len(rows) - 1) * run.config.eval.post_episodes)


def grid_runs(folder: Path) -> dict[str, dict[int, RunState]]:
    """The folder's finished runs, by condition and seed: a grid of one environment."""
    envs = analyse(folder).envs
    if len(envs) != 1:
        raise SystemExit(f"seeds.py: {folder} holds runs of {len(envs)} environments; a grid has one")
    return {c: {r.config.run.seed: r for r in runs} for c, runs in envs[0].runs.items()}


def went_past_early(runs: dict[str, dict[int, RunState]]) -> bool:
    """Whether a Walker2D grid's budget exceeds the treatment grid's, so that its runs have a standing there."""
    return any(
        r.config.run.env == "walker2d" and r.config.run.steps > EARLY for by_seed in runs.values() for r in by_seed.values()
    )


def final_error(run: RunState) -> float:
    return run.metrics[-1]["feature_mse_policy"]


def table(runs: dict[str, dict[int, RunState]]) -> list[str]:
    """One row per seed: per condition, final best (best at 600,000 steps), the centroid's episode
    length, and the extractor's final error on the centroid's data."""
    early = went_past_early(runs)
    columns = []  # (condition, head, cell)
    for c in runs:
        best = "best at the end (at 600,000)" if early else "best at the end"
        columns.append((c, f"{markdown_escaped(c)}: {best}", lambda r: f"{r.best:.1f}" + (
            f" ({value_at(r, EARLY, 'best_post_fitness'):.1f})" if early else "")))
        columns.append((c, "episode length", lambda r: f"{episode_length(r):.0f}"))
        if Condition.parse(c).uses_extractor:
            columns.append((c, "error at the end", lambda r: f"{final_error(r):.3g}"))
    lines = [
        "| seed | " + " | ".join(head for _, head, _ in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for seed in sorted({s for by_seed in runs.values() for s in by_seed}):
        cells = [str(seed)]
        for c, _, cell in columns:
            run = runs[c].get(seed)
            cells.append("" if run is None else cell(run))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def summary(by_condition: dict[str, dict[int, RunState]]) -> list[str]:
    runs = [r for by_seed in by_condition.values() for r in by_seed.values()]
    finals = [r.best for r in runs]
    early = went_past_early(by_condition)
    at_three_quarters = [value_at(r, 0.75 * r.config.run.steps, "best_post_fitness") for r in runs]
    rising = sum(f > b for f, b in zip(finals, at_three_quarters))
    # a ratio of fitnesses says how much only where they are positive (BipedalWalker's can be negative)
    ratio = (
        f" (the median run's best at the end is {np.median(np.divide(finals, at_three_quarters)):.2f} times its best at "
        "three quarters)" if min(at_three_quarters) > 0 else ""
    )
    lines = [f"- The best fitness still rose in the last quarter of the budget in {rising} of {len(runs)} runs{ratio}"]
    if len(runs) >= MIN_RANKED:
        standing = ""
        if early:
            rho, p = spearman([value_at(r, EARLY, "best_post_fitness") for r in runs], finals)
            standing = f"best at 600,000 steps against best at the end: {rho:+.2f} (p = {p:.2g}); "
        rho_episodes, p_episodes = spearman([episode_length(r) for r in runs], finals)
        lines.append(
            f"- Spearman's ρ over the {len(runs)} runs, {standing}the centroid's episode length at the end against "
            f"best at the end: {rho_episodes:+.2f} (p = {p_episodes:.2g})"
        )
    since = "600,000 steps" if early else "the start"
    for c, by_seed in by_condition.items():
        condition, group = Condition.parse(c), list(by_seed.values())
        if not condition.uses_extractor or len(group) < 2:
            continue
        if condition.continual:
            if len(group) < MIN_RANKED:
                continue
            rho, p = spearman([final_error(r) for r in group], [r.best for r in group])
            lines.append(
                f"- {markdown_escaped(c)}'s final extractor error against its best at the end, over its {len(group)} runs: "
                f"Spearman's ρ {rho:+.2f} (p = {p:.2g})"
            )
            continue
        before = np.array([value_at(r, EARLY if early else 0, "feature_mse_policy") for r in group])
        after = np.array([final_error(r) for r in group])
        test = wilcoxon(after, before)
        lines.append(
            f"- {markdown_escaped(c)}'s extractor error on the policy's data, at {since} and at the end: median "
            f"{np.median(before):.3g} and {np.median(after):.3g}, larger at the end in {(after > before).sum()} of "
            f"{len(after)} runs (Wilcoxon signed-rank, p = {test.pvalue:.2g})"
        )
    return lines


def tables(folder: Path) -> str:
    runs = grid_runs(folder)
    return "\n".join([*table(runs), "", *summary(runs)])


if __name__ == "__main__":
    print(tables(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "walker2d-main"))
