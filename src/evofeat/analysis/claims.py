"""The paper's claims (Milano & Nolfi, section 4) as tests on whatever runs a report holds: each
claim is a set of Mann–Whitney comparisons on final performance (or, for figure 3, on the
extractor's end-of-budget error), and a verdict read from them at the paper's p < 0.01.

A verdict is "supported" when every comparison goes the paper's way at p < 0.01 (a "does not
differ" comparison by finding no difference, and at least one comparison by a difference),
"contradicted" when one goes the other way at p < 0.01, and "not supported at this budget"
otherwise: small budgets and few replications cannot confirm a claim, and the table says how far
they are from the paper's 5·10^7 steps and 10 replications. Finding no difference is evidence only
where a difference could have been found: with groups whose smallest possible p is 0.01 or more
(4 against 5, say), the comparison stays open.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from evofeat.analysis.statistics import ALPHA, Comparison, compare, smallest_p

PAPER_BUDGET = 50_000_000
EXTRACTORS = ("AE", "AE-FM", "StS", "FStS")

SUPPORTED, CONTRADICTED, OPEN = "supported", "contradicted", "not supported at this budget"
CONSISTENT = "consistent (no difference at p < 0.01)"


@dataclass(frozen=True)
class Row:
    """One comparison of a claim: a against b on `measure` in `env`."""

    claim: str
    env: str
    a: str
    b: str
    measure: str
    test: Comparison
    verdict: str
    budget: str


@dataclass(frozen=True)
class Claim:
    label: str
    text: str
    rows: list[Row]

    @property
    def verdict(self) -> str:
        verdicts = {row.verdict for row in self.rows}
        if not self.rows:
            return "no runs to test it"
        if CONTRADICTED in verdicts:
            return CONTRADICTED
        if SUPPORTED in verdicts and verdicts <= {SUPPORTED, CONSISTENT}:
            return SUPPORTED
        return OPEN


def _better(test: Comparison, lower_is_better: bool = False) -> str:
    """The verdict on 'a is better than b'."""
    if test.p >= ALPHA:
        return OPEN
    a_wins = test.median_a < test.median_b if lower_is_better else test.median_a > test.median_b
    return SUPPORTED if a_wins else CONTRADICTED


def _no_difference(test: Comparison) -> str:
    if smallest_p(test.n_a, test.n_b) >= ALPHA:
        return OPEN  # no test of these sizes could have found a difference
    return CONSISTENT if test.p >= ALPHA else CONTRADICTED


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def claims(envs: list) -> list[Claim]:
    """Claims (a)-(e) from the report's EnvReports (evofeat.analysis.report), each with the
    comparisons its runs allow."""
    by_env = {e.env: e for e in envs}

    def rows(claim: str, env: str, pairs: list[tuple[str, str]], verdict: Callable[[Comparison], str]) -> list[Row]:
        report = by_env.get(env)
        if report is None:
            return []
        out = []
        budget = ", ".join(f"{b:,}" for b in report.budgets)
        for a, b in pairs:
            if a in report.finals and b in report.finals:
                test = compare(report.finals[a], report.finals[b])
                out.append(Row(claim, env, a, b, "final fitness", test, verdict(test), budget))
        return out

    walker = "walker2d"
    walker_conditions = list(by_env[walker].finals) if walker in by_env else []
    mse_rows = []
    for env in by_env.values():
        budget = ", ".join(f"{b:,}" for b in env.budgets)
        for kind in EXTRACTORS:
            if kind in env.mse and f"{kind}*" in env.mse:
                frozen, star = _finite(env.mse[kind][-1]), _finite(env.mse[f"{kind}*"][-1])
                if frozen.size and star.size:
                    test = compare(frozen, star)
                    verdict = _better(test, lower_is_better=False)  # the frozen error is the larger
                    mse_rows.append(Row("e", env.env, kind, f"{kind}*", "feature MSE at the end", test, verdict, budget))
    return [
        Claim("a", "Every * condition beats its frozen twin on Walker2D",
              rows("a", walker, [(f"{k}*", k) for k in EXTRACTORS], _better)),
        Claim("b", "With continuous training, every extractor beats EtE on Walker2D",
              rows("b", walker, [(f"{k}*", "EtE") for k in EXTRACTORS], _better)),
        Claim("c", "StS* is the best condition on Walker2D",
              rows("c", walker, [("StS*", c) for c in walker_conditions if c != "StS*"], _better)),
        Claim("d", "StS* beats EtE on BipedalWalkerHardcore and the racecar, and does not differ on HalfCheetah",
              rows("d", "bipedal-hardcore", [("StS*", "EtE")], _better)
              + rows("d", "racecar", [("StS*", "EtE")], _better)
              + rows("d", "halfcheetah", [("StS*", "EtE")], _no_difference)),
        Claim("e", "The extractor's error on the policy's data is larger without continuous training (figure 3)",
              mse_rows),
    ]


def merged(reports: list[tuple[str, list[Claim]]]) -> list[Claim]:
    """Claims (a)-(e) with the rows of every report's claims ((its name, its claims)), in
    order: the grids of a reproduction (a main grid, extractor pairs, other environments) each test
    part of a claim at their own budget, and a claim's verdict is read from all of them. With more
    than one report, a row's environment names its report too, unless the report is named after it
    (a grid per environment: `OUT/halfcheetah`)."""
    named = len(reports) > 1
    return [
        Claim(claim.label, claim.text, [
            replace(row, env=f"{row.env}, {name}") if named and name != row.env else row
            for name, found in reports for row in found[i].rows
        ])
        for i, claim in enumerate(reports[0][1])
    ]


def claims_markdown(envs: list) -> list[str]:
    """The claims table of a report page, with one line per comparison."""
    found = claims(envs)
    if not any(c.rows for c in found):
        return []
    lines = [
        "## The paper's claims",
        "",
        f"Each claim of Milano & Nolfi's section 4, tested on the runs above (two-sided Mann–Whitney U, "
        f"p < {ALPHA}; the paper: 10 replications of {PAPER_BUDGET:,} steps). A claim is supported when every "
        "comparison goes its way at p < 0.01, contradicted when one goes the other way at p < 0.01.",
        "",
        "| claim: its verdict | this comparison | env | A | B | on | median A | median B | U | p | Cliff's δ | n | budget |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for claim in found:
        if not claim.rows:
            lines.append(f"| ({claim.label}) {claim.text} | no runs to test it |" + " |" * 11)
        for i, r in enumerate(claim.rows):
            head = f"({claim.label}) {claim.text}: **{claim.verdict}**" if i == 0 else ""
            t = r.test
            lines.append(
                f"| {head} | {r.verdict} | {r.env} | {r.a} | {r.b} | {r.measure} | {t.median_a:.4g} | {t.median_b:.4g} "
                f"| {t.u:g} | {t.p:.3g} | {t.cliffs_delta:+.2f} | {t.n_a} vs {t.n_b} | {r.budget} |"
            )
    return [*lines, ""]


def markdown_escaped(text: str) -> str:
    """Markdown would read the asterisks of StS* ... AE* as emphasis."""
    return text.replace("*", "\\*")


def claims_by_budget(by_budget: dict[int, list[Claim]]) -> list[str]:
    """Each claim's verdict at each budget side by side (the claims of the runs read at each,
    runs.as_of), with how many of its comparisons reach p < 0.01: how a verdict moves with the
    budget."""
    budgets = list(by_budget)
    lines = [
        "| claim | " + " | ".join(f"at {b:,} steps" for b in budgets) + " |",
        "|---|" + "---|" * len(budgets),
    ]
    for i, claim in enumerate(by_budget[budgets[0]]):
        cells = []
        for b in budgets:
            found = by_budget[b][i]
            reached = sum(row.test.p < ALPHA for row in found.rows)
            cells.append(
                f"{found.verdict} ({reached} of {len(found.rows)} at p < {ALPHA})" if found.rows else found.verdict
            )
        lines.append(f"| ({claim.label}) {markdown_escaped(claim.text)} | " + " | ".join(cells) + " |")
    return lines


def claims_summary(found: list[Claim]) -> list[str]:
    """The claims table of `evofeat report --claims` (and the README's): one line per comparison,
    the claim's verdict on its first line, every claim listed even where no run can test it."""
    lines = [
        "| claim | verdict | comparison | medians | U | p | Cliff's δ | runs | budget |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for claim in found:
        head = f"({claim.label}) {markdown_escaped(claim.text)}"
        if not claim.rows:
            lines.append(f"| {head} | no runs to test it | | | | | | | |")
        for i, r in enumerate(claim.rows):
            t = r.test
            first = (head, f"**{claim.verdict}**") if i == 0 else ("", "")
            lines.append(
                f"| {first[0]} | {first[1]} | {markdown_escaped(r.a)} vs {markdown_escaped(r.b)}, {r.measure} ({r.env}) "
                f"| {t.median_a:.4g} vs {t.median_b:.4g} | {t.u:g} | {t.p:.2g} | {t.cliffs_delta:+.2f} "
                f"| {t.n_a} vs {t.n_b} | {r.budget} |"
            )
    return lines
