"""The input ablation's logic (analysis/factors.py): which pairs of cells differ in one factor, and
the sentence that names the factor carrying a difference."""

import numpy as np

from evofeat.analysis.factors import one_factor_tests, which_factor

RUNNING, RAW5 = ("running", 1.0), ("raw", 5.0)
LOW, HIGH = np.array([1.0, 2, 3, 4, 5]), np.array([11.0, 12, 13, 14, 15])


def test_a_two_by_two_gives_two_tests_per_factor_and_the_confounded_pair():
    groups = {("EtE", RUNNING): LOW, ("EtE", RAW5): LOW + 0.5, ("StS*", RUNNING): LOW + 0.2, ("StS*", RAW5): HIGH}
    tests = one_factor_tests(groups)
    assert [(t.factor, t.label) for t in tests] == [
        ("extractor", "StS\\* vs EtE (running statistics)"),
        ("extractor", "StS\\* vs EtE (raw × 5)"),
        ("input", "EtE: raw × 5 vs running statistics"),
        ("input", "StS\\*: raw × 5 vs running statistics"),
        ("both", "StS\\* (raw × 5) vs EtE (running statistics)"),
        ("both", "StS\\* (running statistics) vs EtE (raw × 5)"),
    ]
    raw5 = tests[1].test  # StS* raw × 5 above every EtE raw × 5 run: the exact test's floor
    assert raw5.median_a == 13 and raw5.median_b == 3.5 and raw5.u == 25 and round(raw5.p, 4) == 0.0079


def test_the_sentence_names_the_factor_whose_tests_differ():
    by_input = {("EtE", RUNNING): LOW, ("EtE", RAW5): HIGH, ("StS*", RUNNING): LOW + 0.5, ("StS*", RAW5): HIGH + 0.5}
    assert which_factor(one_factor_tests(by_input)).startswith("The input treatment carries the difference: EtE: raw × 5")
    by_extractor = {("EtE", RUNNING): LOW, ("StS*", RUNNING): HIGH, ("EtE", RAW5): LOW + 0.5, ("StS*", RAW5): HIGH + 0.5}
    assert which_factor(one_factor_tests(by_extractor)).startswith("The extractor carries the difference")
    assert which_factor(one_factor_tests({("EtE", RUNNING): LOW, ("StS*", RAW5): HIGH})) == (
        "No two cells of 2 runs or more differ in one factor alone yet."
    )


def test_a_comparison_too_small_to_reach_the_level_is_named():
    groups = {("EtE", RUNNING): LOW, ("StS*", RUNNING): HIGH[:3]}  # 3 against 5: p >= 0.036
    sentence = which_factor(one_factor_tests(groups))
    assert sentence.startswith("Neither factor changes final fitness at p < 0.01")
    assert "StS\\* vs EtE (running statistics): too few runs to reach p < 0.01" in sentence
