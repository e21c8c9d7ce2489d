"""The treatment table of docs/reproduction.md: StS against StS* under each feature-input treatment,
one experiment folder each, computed from whatever finished runs the folders hold.

    python results/reproduction/treatments.py results/reproduction/treatments

(refresh.py puts them into docs/reproduction.md.)

The per-folder reports (`evofeat report FOLDER`) hold the same tests; this lays them side by side,
because the question is which treatment, if any, lets continual training beat a frozen extractor.
A second table tests each condition's final fitness under every treatment against the authors' raw × 5,
because a treatment can move both twins at once, which the first table cannot show. A third asks
whether StS*'s features drifting under the policy holds it back: each treatment's StS* drift early
and late in the budget, and across every StS* run, Spearman's ρ between late drift and final fitness.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from evofeat.analysis.claims import markdown_escaped
from evofeat.analysis.report import EnvReport, analyse
from evofeat.analysis.statistics import Comparison, compare
from evofeat.errors import EvofeatError

# the folders run.sh writes, with what each feeds the policy (docs/design.md#policy-input)
TREATMENTS = {
    "raw5": "raw × 5 (the authors')",
    "running": "running statistics",
    "raw": "raw",
    "buffer": "buffer statistics",
}
HEADER = (
    "| treatment | runs | StS | StS\\* | U of StS\\* | p | Cliff's δ | MSE StS | MSE StS\\* | p (MSE) | "
    "StS at ¼ | StS\\* at ¼ |"
)


def _quarter(env: EnvReport, condition: str) -> float:
    """The median best-so-far at a quarter of the budget, where StS* was seen to lead before."""
    index = int(np.searchsorted(env.grid, env.grid[-1] / 4))
    return float(np.median(env.curves[condition][:, index]))


def _p(test: Comparison) -> str:
    return f"{test.p:.2g}"


def row(name: str, env: EnvReport) -> str:
    fitness = compare(env.finals["StS*"], env.finals["StS"])
    mse = compare(env.mse["StS"][-1], env.mse["StS*"][-1])
    cells = [
        TREATMENTS[name],
        f"{fitness.n_b} + {fitness.n_a}",
        f"{fitness.median_b:.2f}",
        f"{fitness.median_a:.2f}",
        f"{fitness.u:g}",
        _p(fitness),
        f"{fitness.cliffs_delta:+.2f}",
        f"{mse.median_a:.3g}",
        f"{mse.median_b:.3g}",
        _p(mse),
        f"{_quarter(env, 'StS'):.2f}",
        f"{_quarter(env, 'StS*'):.2f}",
    ]
    return "| " + " | ".join(cells) + " |"


def walkers(root: Path) -> dict[str, EnvReport]:
    """Each treatment folder's walker2d runs, where it holds finished StS and StS* runs."""
    found = {}
    for name in TREATMENTS:
        folder = root / name
        if not any(folder.glob("*/config.toml")):
            continue
        try:
            env = next((e for e in analyse(folder).envs if e.env == "walker2d"), None)
        except EvofeatError:  # no finished run yet
            continue
        if env is not None and {"StS", "StS*"} <= env.finals.keys():
            found[name] = env
    return found


def table(root: Path) -> list[str]:
    return [HEADER, "|" + "---|" * (HEADER.count("|") - 1), *(row(name, env) for name, env in walkers(root).items())]


def against_reference(root: Path, reference: str = "raw5") -> list[str]:
    """Each condition's final fitness under every other treatment, tested against `reference`'s."""
    envs = walkers(root)
    if reference not in envs:
        return []
    lines = [
        f"| condition | treatment | runs | median | median under {TREATMENTS[reference]} | U | p | Cliff's δ |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for condition in ("StS", "StS*"):
        for name, env in envs.items():
            if name != reference:
                test = compare(env.finals[condition], envs[reference].finals[condition])
                lines.append(
                    f"| {markdown_escaped(condition)} | {TREATMENTS[name]} | {test.n_a} + {test.n_b} "
                    f"| {test.median_a:.2f} | {test.median_b:.2f} | {test.u:g} | {_p(test)} | {test.cliffs_delta:+.2f} |"
                )
    return lines


def _drift(env: EnvReport, start: float, stop: float) -> np.ndarray:
    """Each StS* run's median feature_drift over the grid points in (start, stop] of the budget."""
    share = env.grid / env.grid[-1]
    return np.nanmedian(env.drift["StS*"][:, (share > start) & (share <= stop)], axis=1)  # NaN before the first generation


def drift_table(root: Path) -> list[str]:
    envs = {name: env for name, env in walkers(root).items() if "StS*" in env.drift}
    if not envs:
        return []
    lines = ["| treatment | StS\\* drift, first ¼ | StS\\* drift, last ¼ |", "|---|---|---|"]
    late, finals = [], []
    for name, env in envs.items():
        lines.append(f"| {TREATMENTS[name]} | {np.median(_drift(env, 0, 0.25)):.2e} | {np.median(_drift(env, 0.75, 1)):.2e} |")
        late += list(_drift(env, 0.75, 1))
        finals += list(env.finals["StS*"])
    rho = spearmanr(late, finals)
    spearman = f"{len(late)} StS\\* runs: {rho.statistic:+.2f} (p = {rho.pvalue:.2g})"
    return [*lines, "", f"Spearman's ρ, late drift against final fitness, {spearman}"]


def tables(root: Path) -> str:
    return "\n".join([*table(root), "", *against_reference(root), "", *drift_table(root)])


if __name__ == "__main__":
    print(tables(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "treatments"))
