"""The main grid seed by seed (docs/reproduction.md): each run's final best fitness, its best at
the treatment grid's budget, and how long the centroid's episodes last at the end, because the
medians that the paper's test compares hide what the runs do.

    python results/reproduction/seeds.py results/reproduction/walker2d-main

(refresh.py puts it into docs/reproduction.md.)

Below the table: whether the runs were still improving at the end, how well a run's standing at
600,000 steps predicts its end (Spearman's ρ over every run), whether the fitness goes with longer
episodes, and whether the frozen extractor's error on the policy's data grows between 600,000
steps and the end (Wilcoxon's signed-rank test, paired by run: claim (e) says it grows, which the
end-of-budget comparison with StS* does not test).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr, wilcoxon

from evofeat.analysis.claims import markdown_escaped
from evofeat.analysis.report import analyse, value_at
from evofeat.rundir.runs import RunState

EARLY = 600_000  # the treatment grid's budget: the main grid's StS and StS* seeds went on from it
END_SHARE = 0.1  # the last tenth of a run's generations, for its episodes' length


def episode_length(run: RunState) -> float:
    """The centroid's mean post-evaluation episode length over the run's last tenth of generations."""
    rows = run.metrics[-max(2, round(END_SHARE * len(run.metrics))) - 1:]
    post = rows[-1]["steps_post"] - rows[0]["steps_post"]
    return post / ((len(rows) - 1) * run.config.eval.post_episodes)


def walker_runs(folder: Path) -> dict[str, dict[int, RunState]]:
    """The folder's finished walker2d runs, by condition and seed."""
    env = next(e for e in analyse(folder).envs if e.env == "walker2d")
    return {c: {r.config.run.seed: r for r in runs} for c, runs in env.runs.items()}


def table(runs: dict[str, dict[int, RunState]]) -> list[str]:
    """One row per seed: per condition, final best (best at 600,000 steps), the centroid's episode length."""
    conditions = list(runs)
    seeds = sorted({s for by_seed in runs.values() for s in by_seed})
    heads = (f"{markdown_escaped(c)}: best at the end (at 600,000) | episode length" for c in conditions)
    lines = [
        "| seed | " + " | ".join(heads) + " |",
        "|---|" + "---|---|" * len(conditions),
    ]
    for seed in seeds:
        cells = [str(seed)]
        for c in conditions:
            run = runs[c].get(seed)
            if run is None:
                cells += ["", ""]
                continue
            cells += [f"{run.best:.1f} ({value_at(run, EARLY, 'best_post_fitness'):.1f})", f"{episode_length(run):.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def summary(by_condition: dict[str, dict[int, RunState]]) -> list[str]:
    runs = [r for by_seed in by_condition.values() for r in by_seed.values()]
    finals = [r.best for r in runs]
    early = spearmanr([value_at(r, EARLY, "best_post_fitness") for r in runs], finals)
    episodes = spearmanr([episode_length(r) for r in runs], finals)
    late = [r.best / value_at(r, 0.75 * r.config.run.steps, "best_post_fitness") for r in runs]
    lines = [
        f"- The best fitness still rose in the last quarter of the budget in {sum(g > 1 for g in late)} of {len(runs)} "
        f"runs (the median run's best at the end is {np.median(late):.2f} times its best at three quarters)",
        f"- Spearman's ρ over the {len(runs)} runs, best at 600,000 steps against best at the end: "
        f"{early.statistic:+.2f} (p = {early.pvalue:.2g}); the centroid's episode length at the end against "
        f"best at the end: {episodes.statistic:+.2f} (p = {episodes.pvalue:.2g})"
    ]
    frozen = by_condition.get("StS", {})
    if len(frozen) >= 2:
        before = np.array([value_at(r, EARLY, "feature_mse_policy") for r in frozen.values()])
        after = np.array([r.metrics[-1]["feature_mse_policy"] for r in frozen.values()])
        test = wilcoxon(after, before)
        lines.append(
            f"- StS's extractor error on the policy's data, at 600,000 steps and at the end: median "
            f"{np.median(before):.3g} and {np.median(after):.3g}, larger at the end in {(after > before).sum()} of "
            f"{len(after)} runs (Wilcoxon signed-rank, p = {test.pvalue:.2g})"
        )
    return lines


def tables(folder: Path) -> str:
    runs = walker_runs(folder)
    return "\n".join([*table(runs), "", *summary(runs)])


if __name__ == "__main__":
    print(tables(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "walker2d-main"))
