"""Statistics against formulas, scipy and hand-computed cases; the report on synthetic experiments
with known outcomes."""

import math

import numpy as np
import pytest
from scipy import stats

from evofeat.analysis.report import analyse, mse_at, paper_tested, write_report
from evofeat.analysis.statistics import bootstrap_mean_band, compare, step_curve
from evofeat.errors import EvofeatError
from evofeat.rundir.runs import read_run
from helpers import FAKE_BUDGET, assert_one_line_error, fake_run

# -- statistics -----------------------------------------------------------------------------------


def test_step_curve_holds_the_last_record_and_is_nan_outside_the_run():
    grid = np.array([0, 10, 15, 20, 39, 40, 41])
    curve = step_curve(np.array([10, 20, 40]), np.array([1.0, 3.0, 5.0]), grid)
    np.testing.assert_array_equal(curve, [np.nan, 1, 1, 3, 3, 5, np.nan])
    assert np.isnan(step_curve(np.array([]), np.array([]), grid)).all()


def test_bootstrap_band_contains_the_mean_and_narrows_with_more_replications():
    rng = np.random.default_rng(0)
    small, large = rng.normal(size=(5, 3)), rng.normal(size=(80, 3))
    for sample in (small, large):
        mean, low, high = bootstrap_mean_band(sample)
        np.testing.assert_allclose(mean, sample.mean(axis=0))
        assert (low <= mean).all() and (mean <= high).all()
    def width(sample):
        _, low, high = bootstrap_mean_band(sample)
        return high - low

    assert (width(large) < width(small)).all()
    # seeded: the same band twice; a constant sample has no spread at all
    np.testing.assert_array_equal(bootstrap_mean_band(small, seed=3)[1], bootstrap_mean_band(small, seed=3)[1])
    np.testing.assert_allclose(bootstrap_mean_band(np.full((4, 2), 7.0)), np.full((3, 2), 7.0))


def test_bootstrap_band_has_its_width_and_coverage_for_a_normal_sample():
    rng = np.random.default_rng(1)
    n, trials = 40, 300
    samples = rng.normal(loc=2.0, scale=3.0, size=(trials, n))
    covered, widths = 0, []
    for t, sample in enumerate(samples):
        _, low, high = bootstrap_mean_band(sample, confidence=0.9, resamples=500, seed=t)
        covered += bool(low[0] <= 2.0 <= high[0])
        widths.append(high[0] - low[0])
    # normal theory: the 90% interval of the mean is ±1.645 σ/√n wide
    assert np.mean(widths) == pytest.approx(2 * 1.645 * 3.0 / math.sqrt(n), rel=0.1)
    assert 0.84 <= covered / trials <= 0.95


def test_mann_whitney_against_hand_computed_cases_and_scipy():
    separated = compare([1, 2, 3], [4, 5, 6])
    assert (separated.u, separated.p, separated.cliffs_delta) == (0.0, pytest.approx(2 / 20), -1.0)
    # a = 1,3,5 beats b = 2,4,6 in 3 of 9 pairs; exact P(U <= 3) = 7/20 for n = 3, 3
    interleaved = compare([1, 3, 5], [2, 4, 6])
    assert interleaved.u == 3.0 and interleaved.p == pytest.approx(0.7)
    assert interleaved.cliffs_delta == pytest.approx(-1 / 3)
    assert (interleaved.median_a, interleaved.median_b, interleaved.n_a, interleaved.n_b) == (3, 4, 3, 3)
    rng = np.random.default_rng(2)
    for _ in range(5):
        a, b = rng.integers(0, 4, size=6).astype(float), rng.integers(0, 4, size=5).astype(float)  # with ties
        ref = stats.mannwhitneyu(a, b, alternative="two-sided")
        got = compare(a, b)
        assert (got.u, got.p) == (pytest.approx(ref.statistic), pytest.approx(ref.pvalue))
        wins = (a[:, None] > b[None, :]).mean() - (a[:, None] < b[None, :]).mean()
        assert got.cliffs_delta == pytest.approx(wins)
    assert compare([1, 1, 1], [1, 1, 1]).p == 1.0


def test_the_pairs_the_paper_tests():
    assert paper_tested("StS", "StS*") and paper_tested("EtE", "AE*") and paper_tested("StS*", "FStS*")
    assert not paper_tested("EtE", "AE") and not paper_tested("AE", "StS") and not paper_tested("AE*", "FStS*")


# -- the report on synthetic experiments ------------------------------------------------------------

def test_report_finds_a_clear_difference_significant_and_identical_ones_not(tmp_path):
    for seed in range(1, 6):
        fake_run(tmp_path, "EtE", seed, final=10.0 + seed)
        fake_run(tmp_path, "StS*", seed, final=100.0 + seed)
        fake_run(tmp_path, "StS", seed, final=10.0 + seed)
    (env,) = analyse(tmp_path).envs
    tests = {(a, b): s for a, b, s in env.comparisons}
    assert set(tests) == {("EtE", "StS"), ("EtE", "StS*"), ("StS", "StS*")}
    assert tests[("EtE", "StS*")].significant(0.01) and tests[("EtE", "StS*")].cliffs_delta == -1.0
    assert tests[("EtE", "StS")].p == 1.0 and not tests[("EtE", "StS")].significant(0.01)
    np.testing.assert_array_equal(env.finals["StS*"], [101, 102, 103, 104, 105])
    # curves: the mean of the linear climbs at the end of the budget; MSE at start/middle/end
    mean, low, high = env.bands["StS*"]
    assert mean[-1] == pytest.approx(103.0) and low[-1] < 103.0 < high[-1]
    assert np.isnan(mean[0])  # no run has a record at 0 steps
    np.testing.assert_allclose([np.median(v) for v in env.mse["StS"]], [0.5, 1.0, 2.0])
    assert "EtE" not in env.mse

    written = write_report(tmp_path, tmp_path / "report")
    names = {p.name for p in written}
    assert names == {"curves-walker2d.png", "mse-walker2d.png", "drift-walker2d.png", "report.md", "report.html"}
    assert set(env.drift) == {"StS*"}  # a frozen extractor does not move
    assert all(p.stat().st_size > 1000 for p in written)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| EtE | StS* | 13.00 | 103.00 | 0 | 0.00794 | -1.00 | 5 | 5 | yes | ✓ |" in md
    assert "(curves-walker2d.png)" in md and "Replications: EtE 5, StS 5, StS* 5" in md
    # drift at the start, middle and end: generations 1, 2 and 4 of 4 (0.1 / g)
    assert "(drift-walker2d.png)" in md and "| StS* | 0.1 | 0.05 | 0.025 |" in md
    page = (tmp_path / "report" / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 3 and "<table>" in page


def test_report_names_the_steps_its_budget_counts(tmp_path):
    fake_run(tmp_path / "all", "EtE", 1, final=5.0)
    fake_run(tmp_path / "es", "StS", 1, final=5.0, counts="es")
    fake_run(tmp_path / "mixed", "EtE", 1, final=5.0)
    fake_run(tmp_path / "mixed", "StS", 1, final=5.0, counts="es")
    for folder, counted in (("all", "environment steps"), ("es", "ES sample steps"), ("mixed", "counted steps")):
        (env,) = analyse(tmp_path / folder).envs
        assert (env.counted, env.xlabel) == (counted, counted)
        write_report(tmp_path / folder, tmp_path / folder / "report")
        assert f"Budget: 1,000 {counted} per run." in (tmp_path / folder / "report" / "report.md").read_text()
    (env,) = analyse(tmp_path / "es", x="es-steps").envs
    assert env.xlabel == "ES sample steps (the authors' axis)"


def test_report_lists_unfinished_runs_and_keeps_them_out_of_the_statistics(tmp_path):
    for seed in (1, 2):
        fake_run(tmp_path, "EtE", seed, final=5.0)
    fake_run(tmp_path, "EtE", 3, final=50.0, reached=0.5)
    report = analyse(tmp_path)
    assert [r.path.name for r in report.unfinished] == ["walker2d-EtE-s3"]
    assert report.envs[0].finals["EtE"].tolist() == [5.0, 5.0]
    write_report(tmp_path, tmp_path / "report")
    assert "walker2d-EtE-s3 | unfinished | 500 | 1,000" in (tmp_path / "report" / "report.md").read_text()


def test_report_refuses_mixed_budgets_unless_allowed_and_empty_folders(tmp_path):
    fake_run(tmp_path, "EtE", 1, final=1.0, budget=1000)
    fake_run(tmp_path, "EtE", 2, final=2.0, budget=2000)
    with pytest.raises(EvofeatError, match="1,000, 2,000"):
        analyse(tmp_path)
    assert analyse(tmp_path, allow_mixed=True).envs[0].budgets == [1000, 2000]
    (tmp_path / "empty").mkdir()
    with pytest.raises(EvofeatError, match="no run directories"):
        analyse(tmp_path / "empty")


def test_report_refuses_a_conditions_runs_of_other_settings_unless_allowed(tmp_path):
    """Replicates differ in their seed alone: StS* runs of two input treatments in one folder would
    be tested as one sample. Other conditions may differ (EtE has its own input treatment)."""
    fake_run(tmp_path, "StS*", 1, final=1.0, settings={("policy", "input"): "raw"})
    fake_run(tmp_path, "EtE", 1, final=1.0, settings={("policy", "input"): "running"})
    assert analyse(tmp_path).envs[0].finals["StS*"].tolist() == [1.0]
    fake_run(tmp_path, "StS*", 2, final=2.0, settings={("policy", "input"): "running"})
    with pytest.raises(EvofeatError, match="StS\\* on walker2d: walker2d-StS-star-s1 and walker2d-StS-star-s2 differ "
                       "in policy.input: 'raw' against 'running'"):
        analyse(tmp_path)
    assert analyse(tmp_path, allow_mixed=True).envs[0].finals["StS*"].tolist() == [1.0, 2.0]


def test_mse_stages_read_the_first_generation_at_or_past_each_fraction(tmp_path):
    run = read_run(fake_run(tmp_path, "AE", 1, final=1.0, generations=4, mse=1.0).path)
    # generations end at 250, 500, 750, 1000 steps with MSE 1, 2, 3, 4
    assert [mse_at(run, f) for f in (0.0, 0.5, 0.6, 1.0)] == [1.0, 2.0, 3.0, 4.0]
    assert math.isnan(mse_at(run, 1.5))


def test_curves_against_es_steps_use_the_es_samples_steps_only(tmp_path):
    """`--x es-steps`: the authors' axis, where pre-training and post-evaluation steps do not count."""
    for seed in range(1, 4):
        store = fake_run(tmp_path, "StS*", seed, final=10.0)
        rows = store.read_metrics()
        store.truncate_metrics(0)
        for row in rows:  # a third of each generation's steps were ES samples
            store.append_metrics({**row, "steps_es": row["steps"] / 3})
    (env,) = analyse(tmp_path, x="es-steps").envs
    assert env.grid[-1] == pytest.approx(FAKE_BUDGET / 3)
    mean, _, _ = env.bands["StS*"]
    assert mean[-1] == pytest.approx(10.0)
    (by_all_steps,) = analyse(tmp_path).envs
    assert by_all_steps.grid[-1] == FAKE_BUDGET
    with pytest.raises(EvofeatError, match="es-steps"):
        analyse(tmp_path, x="episodes")


def test_reports_need_neither_the_trainer_nor_torch():
    import subprocess
    import sys

    code = (
        "import sys, evofeat.analysis.report, evofeat.rundir.runs; "
        "assert 'torch' not in sys.modules and 'evofeat.training.trainer' not in sys.modules, sorted(sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]


def test_claims_read_their_verdicts_from_the_tests(tmp_path):
    """(a) StS* above StS in all 5 seeds: p = 0.0079 < 0.01, supported, while AE* ties AE, so the
    claim stays open; (b) AE* below EtE in every seed: contradicted; (c) StS* above every other
    condition: supported; (d) no runs of its environments; (e) the frozen error is the larger at
    the end: supported."""
    from evofeat.analysis.claims import CONTRADICTED, OPEN, SUPPORTED, claims

    for seed in range(1, 6):
        fake_run(tmp_path, "EtE", seed, final=50.0 + seed)
        fake_run(tmp_path, "StS", seed, final=10.0 + seed, mse=2.0)
        fake_run(tmp_path, "StS*", seed, final=100.0 + seed, mse=0.1)
        fake_run(tmp_path, "AE*", seed, final=1.0 + seed, mse=0.1)
        fake_run(tmp_path, "AE", seed, final=1.0 + seed, mse=0.1 + seed)  # ties AE*'s fitness exactly
    found = {c.label: c for c in claims(analyse(tmp_path).envs)}
    a = {(r.a, r.b): r for r in found["a"].rows}
    assert set(a) == {("StS*", "StS"), ("AE*", "AE")}
    assert a[("StS*", "StS")].verdict == SUPPORTED and a[("StS*", "StS")].test.p == pytest.approx(2 / 252)
    assert a[("AE*", "AE")].verdict == OPEN and found["a"].verdict == OPEN
    assert found["b"].verdict == CONTRADICTED  # AE* below EtE in every seed
    assert {r.b for r in found["c"].rows} == {"EtE", "StS", "AE", "AE*"} and found["c"].verdict == SUPPORTED
    assert found["d"].rows == [] and found["d"].verdict == "no runs to test it"
    e = {(r.a, r.b): r.verdict for r in found["e"].rows}
    assert e == {("StS", "StS*"): SUPPORTED, ("AE", "AE*"): SUPPORTED}
    md = (write_report(tmp_path, tmp_path / "report") and (tmp_path / "report" / "report.md").read_text())
    assert "## The paper's claims" in md
    assert "| (b) With continuous training, every extractor beats EtE on Walker2D: **contradicted** | contradicted |" in md


def test_report_claims_prints_one_line_per_comparison_with_its_numbers_and_writes_nothing(tmp_path):
    """`evofeat report --claims`: StS* above StS in all 5 seeds gives U = 25 of the 25 pairs,
    p = 2/252 and δ = +1 under a supported verdict; the claims no run can test are listed too."""
    from helpers import evofeat

    for seed in range(1, 6):
        fake_run(tmp_path, "StS", seed, final=10.0 + seed, mse=2.0)
        fake_run(tmp_path, "StS*", seed, final=100.0 + seed, mse=0.1)
    result = evofeat("report", str(tmp_path), "--claims")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith("| claim | verdict | comparison | medians | U | p | Cliff's δ | runs | budget |")
    a = next(line for line in lines if line.startswith("| (a) "))
    assert (
        "| **supported** | StS\\* vs StS, final fitness (walker2d) | 103 vs 13 | 25 | 0.0079 | +1.00 | 5 vs 5 | 1,000 |" in a
    )
    assert any(line.startswith("| (d) ") and "| no runs to test it |" in line for line in lines)
    e = next(line for line in lines if line.startswith("| (e) "))
    assert "StS vs StS\\*, feature MSE at the end (walker2d) | 8 vs 0.4 | 25 |" in e  # mse × 4 generations
    assert not (tmp_path / "report").exists()


def test_claims_of_several_folders_gather_each_claims_rows_and_read_the_verdict_from_all(tmp_path):
    """A main grid (StS, StS*) and a pairs grid (AE, AE*) at another budget: (a) holds StS*'s row
    from the first folder (supported) and AE*'s from the second (tied: open), so (a) is open; a
    folder that cannot test a claim adds no row to it."""
    from helpers import evofeat

    main, pairs, racecar = tmp_path / "main", tmp_path / "pairs", tmp_path / "racecar"
    for seed in range(1, 6):
        fake_run(main, "StS", seed, final=10.0 + seed, mse=2.0)
        fake_run(main, "StS*", seed, final=100.0 + seed, mse=0.1)
        fake_run(pairs, "AE", seed, final=1.0 + seed, budget=500, mse=0.3)
        fake_run(pairs, "AE*", seed, final=1.0 + seed, budget=500, mse=0.1)
    result = evofeat("report", main, pairs, "--claims")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    a = [line for line in lines if "final fitness" in line and "(walker2d, " in line and "vs EtE" not in line]
    assert a[0].startswith("| (a) Every \\* condition beats its frozen twin on Walker2D |")
    assert "| **not supported at this budget** | StS\\* vs StS, final fitness (walker2d, main)" in a[0]
    assert a[0].endswith("| 5 vs 5 | 1,000 |") and a[1].startswith("|  |  | AE\\* vs AE, final fitness (walker2d, pairs)")
    assert a[1].endswith("| 5 vs 5 | 500 |")
    e = [line for line in lines if "feature MSE at the end" in line]
    assert len(e) == 2 and e[0].startswith("| (e) ") and "**supported**" in e[0]
    assert result.stdout.count("(c) StS\\* is the best") == 1
    assert len(lines) == 2 + 2 + 1 + 1 + 1 + 2  # header; (a) 2 rows, (b) none, (c) 1, (d) none, (e) 2

    # a grid per environment, named after it, is named once
    for seed in range(1, 3):
        fake_run(racecar, "StS*", seed, final=10.0 + seed, env="racecar")
        fake_run(racecar, "EtE", seed, final=1.0 + seed, env="racecar")
    d = [line for line in evofeat("report", main, racecar, "--claims").stdout.splitlines() if line.startswith("| (d) ")]
    assert len(d) == 1 and "| StS\\* vs EtE, final fitness (racecar) |" in d[0], d

    assert_one_line_error(evofeat("report", main, pairs), "got 2 folders", "--claims")


def test_the_same_runs_give_the_same_figure_files_in_every_format(tmp_path):
    """A committed report changes only where its numbers do: no creation date, no random SVG ids."""
    for seed in range(1, 4):
        fake_run(tmp_path / "runs", "StS", seed, final=10.0 + seed)
        fake_run(tmp_path / "runs", "StS*", seed, final=20.0 + seed)
    first, second = (write_report(tmp_path / "runs", tmp_path / name, formats=["png", "svg", "pdf"]) for name in "ab")
    assert [p.name for p in first] == [p.name for p in second]
    for a, b in zip(first, second):
        assert a.read_bytes() == b.read_bytes(), a.name


@pytest.mark.parametrize("seeds, verdict", [(2, "not supported at this budget"), (5, "consistent (no difference at p < 0.01)")])
def test_no_difference_is_found_only_where_a_difference_could_have_been(tmp_path, seeds, verdict):
    """(d)'s HalfCheetah half: StS* and EtE interleaved. With 2 against 2 the smallest possible p is
    1/3, so no test could find a difference and finding none says nothing; with 5 against 5 it is
    0.0079, and none found is the paper's result. Either way no run of the racecar or
    BipedalWalkerHardcore says StS* beats EtE there, so (d) as a whole is not supported."""
    from evofeat.analysis.claims import OPEN, claims

    for seed in range(1, seeds + 1):
        fake_run(tmp_path, "EtE", seed, final=10.0 * seed, env="halfcheetah")
        fake_run(tmp_path, "StS*", seed, final=10.0 * seed + 5.0, env="halfcheetah")
    d = {c.label: c for c in claims(analyse(tmp_path).envs)}["d"]
    assert [(r.env, r.a, r.b, r.verdict) for r in d.rows] == [("halfcheetah", "StS*", "EtE", verdict)]
    assert d.verdict == OPEN


def test_a_run_taken_further_reads_at_its_first_budget_as_the_run_that_stopped_there(tmp_path):
    """runs.as_of: a StS* run trained to 1,000 steps and resumed to 2,000 reads, at 1,000, as the
    run of budget 1,000: the same rows but wall_time (the feature metrics too), finished, under
    run.steps = 1,000; a run cannot be read at a budget above its own."""
    import evofeat
    from evofeat.rundir.runs import as_of
    from helpers import CLOCK_COLUMNS, tiny_settings

    features = {
        "features.random_episodes": 10, "features.pretrain_epochs": 2, "features.continual_epochs": 1,
        "features.hidden": 8, "features.replace_fraction": 0.05,
    }
    settings = {"out": tmp_path, "condition": "StS*", "backend": "serial", "progress": False,
                "overrides": tiny_settings(**features)}
    short = evofeat.train(steps=1000, **settings)
    longer = evofeat.resume(evofeat.train(steps=1000, exist_ok="resume", **{**settings, "out": tmp_path / "b"}).path,
                            steps=2000, progress=False)
    read = as_of(read_run(longer.path), 1000)
    stopped = read_run(short.path)
    assert len(read_run(longer.path).metrics) > len(read.metrics) == len(stopped.metrics) >= 2
    without_time = lambda rows: [{k: v for k, v in row.items() if k not in CLOCK_COLUMNS} for row in rows]
    np.testing.assert_equal(without_time(read.metrics), without_time(stopped.metrics))
    assert read.config.run.steps == 1000 and read.finished and read.status == "finished"
    assert as_of(stopped, 2000) is None


def test_claims_at_several_budgets_read_each_run_up_to_each(tmp_path):
    """`evofeat report --claims --at`: StS* pulls away from StS only late (tied at the first
    budget, every run above at the last), so (a) is open at the first budget and supported at the
    last; a folder of a smaller budget tests nothing at a larger one; bad budgets are named."""
    from helpers import evofeat

    main, pairs = tmp_path / "main", tmp_path / "pairs"
    for seed in range(1, 6):
        fake_run(main, "StS", seed, final=10.0 + seed, budget=4000)
        # StS's best so far up to 2,000 steps (generation 2 of 4), then far above it
        late = lambda g, seed=seed: (10.0 + seed) * g / 4 if g <= 2 else (100.0 + seed) * g / 4
        fake_run(main, "StS*", seed, final=100.0 + seed, budget=4000, best=late)
        fake_run(pairs, "AE", seed, final=1.0 + seed, budget=2000)
        fake_run(pairs, "AE*", seed, final=10.0 + seed, budget=2000)
    result = evofeat("report", main, pairs, "--claims", "--at", "2000,4000")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "| claim | at 2,000 steps | at 4,000 steps |"
    a = next(line for line in lines if line.startswith("| (a) "))
    assert a.endswith("| not supported at this budget (1 of 2 at p < 0.01) | supported (1 of 1 at p < 0.01) |"), a
    at_first = lines[lines.index("At 2,000 steps:") : lines.index("At 4,000 steps:")]
    assert any("StS\\* vs StS, final fitness (walker2d, main) | 6.5 vs 6.5 |" in line for line in at_first)
    assert any("AE\\* vs AE, final fitness (walker2d, pairs) | 13 vs 4 |" in line for line in at_first)
    at_last = lines[lines.index("At 4,000 steps:") :]
    assert not any("(walker2d, pairs)" in line for line in at_last)
    assert any("StS\\* vs StS, final fitness (walker2d, main) | 103 vs 13 |" in line and "| 4,000 |" in line for line in at_last)

    assert_one_line_error(evofeat("report", main, "--claims", "--at", "2000,lots"), "'lots' is not a number of steps")
    assert_one_line_error(evofeat("report", main, main, "--inputs", "--at", "2000"), "not --inputs")


def test_at_without_claims_marks_those_steps_on_every_curves_panel(tmp_path):
    """`evofeat report --at 2000`: a grid taken further shows where its earlier budget ended."""
    from evofeat.analysis.figures import curves_figure
    from helpers import evofeat

    for seed in range(1, 4):
        fake_run(tmp_path, "StS", seed, final=10.0 + seed, budget=4000)
        fake_run(tmp_path, "StS*", seed, final=20.0 + seed, budget=4000)
    env = analyse(tmp_path).envs[0]
    figure = curves_figure(env.env, env.grid, env.bands, env.curves, 0.9, env.xlabel, marks=[2000])
    assert len(figure.axes) == 2
    for ax in figure.axes:
        vertical = [line for line in ax.lines if np.array_equal(line.get_xdata(), [2000, 2000])]
        assert len(vertical) == 1 and any(t.get_text() == "2,000" for t in ax.texts)
    result = evofeat("report", tmp_path, "--at", "2000", "--out", tmp_path / "marked")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "marked" / "curves-walker2d.png").is_file()
