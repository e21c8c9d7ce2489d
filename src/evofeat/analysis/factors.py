"""The input ablation (docs/reproduction.md#the-input-ablation): EtE against StS* changes two things
when the two see their inputs differently (the authors give EtE running statistics and StS* its
features raw × 5), so a difference between them may be the extractor's or the input treatment's.
The folders' runs are grouped by (condition, input treatment), and every pair of groups that
differ in one of the two factors alone is tested on final fitness: at a fixed treatment, the
extractor; for a fixed condition, the treatment.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass

import numpy as np

from evofeat.analysis.claims import markdown_escaped
from evofeat.analysis.report import analyse
from evofeat.analysis.statistics import ALPHA, Comparison, compare, smallest_p
from evofeat.config import CONDITIONS, Config

# policy.input in the words of docs/design.md#policy-input, in the order the tables give them
INPUTS = {"running": "running statistics", "buffer": "buffer statistics", "raw": "raw"}


def treatment(config: Config) -> tuple[str, float]:
    """(policy.input, policy.input_scale): what the run's policy sees of its input."""
    return config.policy.input, config.policy.input_scale


def treatment_name(key: tuple[str, float]) -> str:
    name, scale = key
    return INPUTS[name] + (f" × {scale:g}" if scale != 1 else "")


@dataclass(frozen=True)
class OneFactor:
    """A test between two groups that differ in one factor, 'extractor' or 'input', or in 'both'
    (the comparison the ablation takes apart)."""

    factor: str
    label: str
    test: Comparison

    @property
    def can_pass(self) -> bool:
        """Whether these sample sizes allow p < ALPHA at all (3 against 5 runs cannot reach 0.01)."""
        return smallest_p(self.test.n_a, self.test.n_b) < ALPHA


def cells(*paths: str | os.PathLike[str], allow_mixed: bool = False) -> dict[str, dict[tuple[str, tuple[str, float]], np.ndarray]]:
    """Per environment, each (condition, treatment)'s final best fitnesses over the folders'
    finished runs; a folder named twice counts once."""
    found: dict[str, dict[tuple[str, tuple[str, float]], list[float]]] = {}
    for path in dict.fromkeys(os.fspath(p) for p in paths):
        for env in analyse(path, allow_mixed).envs:
            for condition, runs in env.runs.items():
                for run in runs:
                    found.setdefault(env.env, {}).setdefault((condition, treatment(run.config)), []).append(run.best)
    return {env: {key: np.array(values) for key, values in groups.items()} for env, groups in found.items()}


def one_factor_tests(groups: dict[tuple[str, tuple[str, float]], np.ndarray]) -> list[OneFactor]:
    """Every pair of groups of 2 runs or more that share a treatment (the extractor's tests: the
    later condition of the paper's order against the earlier) or a condition (the treatment's:
    the later treatment of INPUTS against the earlier), then those that share neither."""
    conditions, treatments = _ordered(groups)
    tests = []
    for key in treatments:
        for a, b in itertools.combinations(conditions, 2):
            if _testable(groups, (a, key), (b, key)):
                label = f"{markdown_escaped(b)} vs {markdown_escaped(a)} ({treatment_name(key)})"
                tests.append(OneFactor("extractor", label, compare(groups[(b, key)], groups[(a, key)])))
    for condition in conditions:
        for a, b in itertools.combinations(treatments, 2):
            if _testable(groups, (condition, a), (condition, b)):
                label = f"{markdown_escaped(condition)}: {treatment_name(b)} vs {treatment_name(a)}"
                tests.append(OneFactor("input", label, compare(groups[(condition, b)], groups[(condition, a)])))
    for (a, ta), (b, tb) in itertools.combinations([(c, t) for c in conditions for t in treatments], 2):
        if a != b and ta != tb and _testable(groups, (a, ta), (b, tb)):  # the confounded comparison, for context
            label = f"{markdown_escaped(b)} ({treatment_name(tb)}) vs {markdown_escaped(a)} ({treatment_name(ta)})"
            tests.append(OneFactor("both", label, compare(groups[(b, tb)], groups[(a, ta)])))
    return tests


def _ordered(groups: dict) -> tuple[list[str], list[tuple[str, float]]]:
    conditions = [c for c in CONDITIONS if any(key[0] == c for key in groups)]
    treatments = sorted({key[1] for key in groups}, key=lambda t: (list(INPUTS).index(t[0]), t[1]))
    return conditions, treatments


def _testable(groups: dict, a: tuple, b: tuple) -> bool:
    return a in groups and b in groups and len(groups[a]) >= 2 and len(groups[b]) >= 2


def which_factor(tests: list[OneFactor]) -> str:
    """One sentence: the factor whose one-factor tests differ at p < ALPHA, among those that can."""
    tests = [t for t in tests if t.factor != "both"]
    if not tests:
        return "No two cells of 2 runs or more differ in one factor alone yet."
    differ = {factor: [t for t in tests if t.factor == factor and t.test.p < ALPHA] for factor in ("extractor", "input")}
    untestable = [t.label for t in tests if not t.can_pass]
    caveat = f" ({', '.join(untestable)}: too few runs to reach p < {ALPHA:g})" if untestable else ""
    if differ["input"] and not differ["extractor"]:
        return f"The input treatment carries the difference: {_listed(differ['input'])}, and no extractor test does{caveat}."
    if differ["extractor"] and not differ["input"]:
        return f"The extractor carries the difference: {_listed(differ['extractor'])}, and no treatment test does{caveat}."
    if differ["extractor"]:
        return f"Both factors change final fitness: {_listed(differ['extractor'] + differ['input'])}{caveat}."
    return f"Neither factor changes final fitness at p < {ALPHA:g} at this budget{caveat}."


def _listed(tests: list[OneFactor]) -> str:
    return "; ".join(f"{t.label} differs (p = {t.test.p:.2g})" for t in tests)


def factor_tables(*paths: str | os.PathLike[str], allow_mixed: bool = False) -> list[str]:
    """Markdown: per environment, the medians of final best fitness by condition × treatment (runs
    in brackets), the one-factor tests, and which factor carries the difference."""
    lines: list[str] = []
    for env, groups in cells(*paths, allow_mixed=allow_mixed).items():
        conditions, treatments = _ordered(groups)
        lines += [f"**{env}**, final best fitness, median (runs):", ""]
        lines.append("| condition | " + " | ".join(treatment_name(t) for t in treatments) + " |")
        lines.append("|---|" + "---|" * len(treatments))
        for condition in conditions:
            medians = [f"{np.median(groups[(condition, t)]):.4g} ({len(groups[(condition, t)])})" if (condition, t) in groups else "–" for t in treatments]
            lines.append(f"| {markdown_escaped(condition)} | " + " | ".join(medians) + " |")
        tests = one_factor_tests(groups)
        lines += ["", "| factor | comparison | medians | U | p | Cliff's δ | runs |", "|---|---|---|---|---|---|---|"]
        for t in tests:
            s = t.test
            lines.append(
                f"| {t.factor} | {t.label} | {s.median_a:.4g} vs {s.median_b:.4g} | {s.u:g} | {s.p:.2g} "
                f"| {s.cliffs_delta:+.2f} | {s.n_a} vs {s.n_b} |"
            )
        lines += ["", which_factor(tests), ""]
    return lines[:-1]
