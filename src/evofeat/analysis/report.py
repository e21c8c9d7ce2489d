"""The report of an experiment folder (DESIGN §7): per environment the best-so-far curves, the MSE
boxplots, final performance and Mann–Whitney U tests between conditions, then the paper's claims
as a table (analysis/claims.py), in PNG figures, a Markdown page and a self-contained HTML page
with the same content.

Only finished runs enter figures and statistics (an unfinished run's "final" fitness is not
final); the report lists the unfinished and failed ones.
"""

from __future__ import annotations

import base64
import itertools
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evofeat.analysis.claims import claims_markdown
from evofeat.analysis.figures import Band, draw_curves, draw_drift, draw_mse
from evofeat.analysis.statistics import ALPHA, Comparison, bootstrap_mean_band, compare, smallest_p, step_curve
from evofeat.config import CONDITIONS, Condition, differences, results_neutral
from evofeat.errors import EvofeatError
from evofeat.messages import count
from evofeat.rundir.runs import RunState, as_of, read_runs

CONFIDENCE = 0.9  # the paper's band: 90% bootstrap confidence interval of the mean
# fewer runs than this get no band: their figure draws the runs themselves (a bootstrap of 2 to 4
# runs has 3 to 35 distinct resamples, and its percentile band says little about the mean)
MIN_BAND_RUNS = 5
RESAMPLES = 1000
GRID_POINTS = 201
STAGES = {"start": 0.0, "middle": 0.5, "end": 1.0}  # of the budget, as in figure 3


def paper_tested(a: str, b: str) -> bool:
    """The comparisons the paper reports: X vs X*, EtE vs each X*, and StS* vs the other * ones."""
    x, y = Condition.parse(a), Condition.parse(b)
    return (
        x.kind == y.kind
        or ("EtE" in (a, b) and (x.continual or y.continual))
        or ("StS*" in (a, b) and x.continual and y.continual)
    )


def value_at(run: RunState, steps: float, column: str) -> float:
    """`column` of the run's first generation at or past `steps` (NaN if it never got there)."""
    return next((row[column] for row in run.metrics if row["steps"] >= steps), float("nan"))


def mse_at(run: RunState, fraction: float, column: str = "feature_mse_policy") -> float:
    """`column` (the MSE on the centroid's data) of the first generation at or past `fraction` of
    the budget (the first generation for 0: the pre-trained extractor on the first centroid's data)."""
    return value_at(run, fraction * run.config.run.steps, column)


@dataclass
class EnvReport:
    env: str
    budgets: list[int]
    runs: dict[str, list[RunState]]  # finished runs by condition, in the paper's order
    grid: np.ndarray = field(init=False)
    bands: dict[str, Band] = field(init=False)  # low and high NaN with fewer than MIN_BAND_RUNS runs
    curves: dict[str, np.ndarray] = field(init=False)  # each run's best so far on the grid
    finals: dict[str, np.ndarray] = field(init=False)
    comparisons: list[tuple[str, str, Comparison]] = field(init=False)
    mse: dict[str, list[np.ndarray]] = field(init=False)
    drift: dict[str, np.ndarray] = field(init=False)  # * conditions: each run's feature_drift on the grid
    x: str = "steps"  # the curves' x axis: a metrics column, X_AXES

    def __post_init__(self) -> None:
        end = max(self.budgets) if self.x == "steps" else max(r.metrics[-1][self.x] for rs in self.runs.values() for r in rs)
        self.grid = np.linspace(0, end, GRID_POINTS)
        self.curves = {c: np.array([step_curve(*_curve(r, self.x), self.grid) for r in runs]) for c, runs in self.runs.items()}
        self.bands = {c: self._band(curves) for c, curves in self.curves.items()}
        self.finals = {c: np.array([r.best for r in runs]) for c, runs in self.runs.items()}
        self.comparisons = [
            (a, b, compare(self.finals[a], self.finals[b])) for a, b in itertools.combinations(self.runs, 2)
        ]
        self.mse = {
            c: [np.array([mse_at(r, f) for r in runs]) for f in STAGES.values()]
            for c, runs in self.runs.items()
            if any(np.isfinite(mse_at(r, 0.0)) for r in runs)
        }
        self.drift = {
            c: np.array([step_curve(*_curve(r, self.x, "feature_drift"), self.grid) for r in runs])
            for c, runs in self.runs.items()
            if Condition.parse(c).continual and any(np.isfinite(mse_at(r, 0.0, "feature_drift")) for r in runs)
        }

    @property
    def counted(self) -> str:
        """What the budget, and so the `steps` axis, counts (run.budget_counts): every environment
        step, or the ES samples' only, as the authors' code does."""
        kinds = {r.config.run.budget_counts for runs in self.runs.values() for r in runs}
        if kinds == {"all"}:
            return "environment steps"
        return "ES sample steps" if kinds == {"es"} else "counted steps"

    @property
    def xlabel(self) -> str:
        return self.counted if self.x == "steps" else dict(X_AXES.values())[self.x]

    def _band(self, curves: np.ndarray) -> Band:
        """Mean and band where every replication has reached the step (a mean over a changing set
        of runs would jump where one of them stops); the mean alone below MIN_BAND_RUNS runs."""
        complete = np.isfinite(curves).all(axis=0)
        band = np.full((3, self.grid.size), np.nan)
        if complete.any():
            if len(curves) >= MIN_BAND_RUNS:
                band[:, complete] = bootstrap_mean_band(curves[:, complete], CONFIDENCE, RESAMPLES)
            else:
                band[0, complete] = curves[:, complete].mean(axis=0)
        return band[0], band[1], band[2]


def _curve(run: RunState, x: str, column: str = "best_post_fitness") -> tuple[np.ndarray, np.ndarray]:
    return np.array([r[x] for r in run.metrics]), np.array([r[column] for r in run.metrics])


# The curves' x axis: every environment step of a run (evofeat's budget), or only the ES samples'
# steps, as the authors' code counts them, to lay curves beside the paper's on its own axis.
X_AXES = {"steps": ("steps", "environment steps"), "es-steps": ("steps_es", "ES sample steps (the authors' axis)")}


@dataclass
class Report:
    folder: Path
    envs: list[EnvReport]
    unfinished: list[RunState]
    failed: list[RunState]


# what replicates of one condition may differ in: their seed, and what never changes a run's numbers
# (their budgets are checked on their own, with a message of their own)
REPLICATES_MAY_DIFFER = results_neutral("steps", "seed")


def refuse_mixed(folder: str | os.PathLike[str], runs: list[RunState]) -> None:
    """A condition's runs in one folder are replicates, and its tests count them as such: runs of
    other budgets, or other settings (another policy.input, say), would be compared as if they
    were one sample. An environment's conditions are compared at one budget."""
    for env in dict.fromkeys(r.config.run.env for r in runs):
        budgets = sorted({r.config.run.steps for r in runs if r.config.run.env == env})
        if len(budgets) > 1:
            raise EvofeatError(
                f"{folder} mixes budgets for {env} ({', '.join(f'{b:,}' for b in budgets)} steps): "
                "report them together with --allow-mixed, or report separate folders"
            )
    first: dict[tuple[str, str], tuple[RunState, dict]] = {}  # each condition's first run, and its settings
    for run in runs:
        key = (run.config.run.env, run.config.run.condition)
        settings = run.config.model_dump(exclude=REPLICATES_MAY_DIFFER)
        other, other_settings = first.setdefault(key, (run, settings))
        if diff := differences(other_settings, settings, form="{old!r} against {new!r}"):
            raise EvofeatError(
                f"{folder} mixes settings for {key[1]} on {key[0]}: {other.path.name} and {run.path.name} differ in "
                f"{'; '.join(diff)}: report them together with --allow-mixed, or report separate folders"
            )


def analyse(folder: str | os.PathLike[str], allow_mixed: bool = False, x: str = "steps", at: int | None = None) -> Report:
    """Every figure's data and every test of the experiment in `folder`; `x` is a key of X_AXES.
    `allow_mixed` accepts a condition's runs with different budgets or settings as one sample.
    `at`: the runs as runs of that budget would read (runs.as_of; a folder none of whose runs has
    that budget or more gives a report without environments)."""
    if x not in X_AXES:
        raise EvofeatError(f"unknown x axis {x!r}: use one of {', '.join(X_AXES)}")
    runs = read_runs(folder)
    if at is not None:
        runs = [r for r in (as_of(run, at) for run in runs) if r is not None]
        if not runs:
            return Report(Path(folder), [], unfinished=[], failed=[])
    envs = list(dict.fromkeys(r.config.run.env for r in runs))
    if not allow_mixed:
        refuse_mixed(folder, runs)
    finished = [r for r in runs if r.finished]
    if not finished:
        raise EvofeatError(f"{folder} has no finished run yet ({len(runs)} runs; see `evofeat status {folder}`)")
    reports = []
    for env in envs:
        of_env = [r for r in finished if r.config.run.env == env]
        if of_env:
            by_condition = {c: [r for r in of_env if r.config.run.condition == c] for c in CONDITIONS}
            budgets = sorted({r.config.run.steps for r in of_env})
            reports.append(EnvReport(env, budgets, {c: v for c, v in by_condition.items() if v}, x=X_AXES[x][0]))
    return Report(
        Path(folder),
        reports,
        unfinished=[r for r in runs if r.status in ("unfinished", "running", "not started")],
        failed=[r for r in runs if r.status == "failed"],
    )


# -- the page -------------------------------------------------------------------------------------


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return [*lines, *("| " + " | ".join(row) + " |" for row in rows), ""]


def _median(values: np.ndarray) -> str:
    finite = values[np.isfinite(values)]
    return f"{np.median(finite):.4g}" if finite.size else "–"


def _comparison_row(a: str, b: str, s: Comparison) -> list[str]:
    return [
        a, b, f"{s.median_a:.2f}", f"{s.median_b:.2f}", f"{s.u:g}", f"{s.p:.3g}", f"{s.cliffs_delta:+.2f}",
        str(s.n_a), str(s.n_b), "yes" if s.significant(ALPHA) else "no", "✓" if paper_tested(a, b) else "",
    ]


def _env_section(env: EnvReport, image: Callable[[str], str], fmt: str) -> list[str]:
    replications = ", ".join(f"{c} {len(runs)}" for c, runs in env.runs.items())
    lines = [
        f"## {env.env}",
        "",
        f"Budget: {' and '.join(f'{b:,}' for b in env.budgets)} {env.counted} per run. "
        f"Replications: {replications}.",
        "",
        f"![best fitness so far, {env.env}]({image(curves_file(env.env, fmt))})",
        "",
        "### Final performance",
        "",
        *_table(
            ["condition", "n", "median", "mean", "min", "max"],
            [[c, str(v.size), *(f"{f(v):.2f}" for f in (np.median, np.mean, np.min, np.max))] for c, v in env.finals.items()],
        ),
    ]
    if env.comparisons:
        header = ["A", "B", "median A", "median B", "U", "p", "Cliff's δ", "n A", "n B", f"p < {ALPHA}", "in the paper"]
        lines += ["### Mann–Whitney U tests on final performance", ""]
        lines += _table(header, [_comparison_row(a, b, s) for a, b, s in env.comparisons])
        lines += _reachability([s for _, _, s in env.comparisons])
    if env.mse:
        lines += ["### Feature extractor MSE", "", f"![extractor MSE, {env.env}]({image(mse_file(env.env, fmt))})", ""]
        lines += _table(
            ["condition", *(f"median at {stage}" for stage in STAGES)],
            [[c, *(_median(v) for v in values)] for c, values in env.mse.items()],
        )
        tests = _mse_tests(env.mse)
        if tests:
            lines += ["Mann–Whitney U tests on `feature_mse_policy`, each extractor without against with `*`:", ""]
            lines += _table(
                ["A", "B", "stage", "median A", "median B", "U", "p", "Cliff's δ", "n A", "n B"],
                [[a, b, stage, f"{s.median_a:.4g}", f"{s.median_b:.4g}", f"{s.u:g}", f"{s.p:.3g}",
                  f"{s.cliffs_delta:+.2f}", str(s.n_a), str(s.n_b)] for a, b, stage, s in tests],
            )
            lines += _reachability([s for *_, s in tests])
    if env.drift:
        lines += [
            "### Feature drift",
            "",
            "`feature_drift`: how far each generation's training moved the features, as the mean square "
            "difference between the extractor's features before and after it, on a fixed probe (the first "
            "steps of the random dataset).",
            "",
            f"![feature drift, {env.env}]({image(drift_file(env.env, fmt))})",
            "",
        ]
        lines += _table(
            ["condition", *(f"median at {stage}" for stage in STAGES)],
            [[c, *(_median(np.array([mse_at(r, f, "feature_drift") for r in env.runs[c]])) for f in STAGES.values())]
             for c in env.drift],
        )
    return lines


def _mse_tests(mse: dict[str, list[np.ndarray]]) -> list[tuple[str, str, str, Comparison]]:
    """X against X* at every stage but the start (where both have the same pre-trained extractor)."""
    tests = []
    for kind in [c for c in mse if not Condition.parse(c).continual and f"{c}*" in mse]:
        for i, stage in enumerate(STAGES):
            a, b = mse[kind][i], mse[f"{kind}*"][i]
            a, b = a[np.isfinite(a)], b[np.isfinite(b)]
            if i > 0 and a.size and b.size:
                tests.append((kind, f"{kind}*", stage, compare(a, b)))
    return tests


def _reachability(comparisons: list[Comparison]) -> list[str]:
    """A note when the group sizes cannot give p < ALPHA at all, whatever the data."""
    floors = sorted({(s.n_a, s.n_b, smallest_p(s.n_a, s.n_b)) for s in comparisons if smallest_p(s.n_a, s.n_b) >= ALPHA})
    if not floors:
        return []
    sizes = ", ".join(f"{p:.3g} with {count(a, 'run')} against {b}" for a, b, p in floors)
    return [f"With these group sizes p < {ALPHA} cannot be reached: the smallest possible p is {sizes}. Run more seeds.", ""]


def markdown(report: Report, image: Callable[[str], str], fmt: str = "png") -> str:
    """The report page; `image(name)` gives the reference of a figure (a file name, a data URI)."""
    lines = [
        f"# evofeat report: {report.folder}",
        "",
        f"Best post-evaluated fitness so far: mean over replications, band = {CONFIDENCE:.0%} percentile "
        f"bootstrap confidence interval of the mean ({RESAMPLES} resamples), drawn from {MIN_BAND_RUNS} replications "
        "on (with fewer, the figure shows each run instead). Final performance = best "
        f"post-evaluated fitness at the end of the budget. Mann–Whitney U tests are two-sided; Cliff's δ = "
        f"P(A > B) − P(A < B); significance at p < {ALPHA}. Only finished runs are included.",
        "",
    ]
    left_out = report.unfinished + report.failed
    if left_out:
        lines += ["## Runs left out", ""]
        lines += _table(
            ["run", "state", "steps", "budget", "error"],
            [[r.path.name, r.status, f"{r.steps:,}", f"{r.config.run.steps:,}", r.error or ""] for r in left_out],
        )
    for env in report.envs:
        lines += _env_section(env, image, fmt)
    lines += claims_markdown(report.envs)
    return "\n".join(lines)


FORMATS = ("png", "pdf", "svg")
PAGE_FORMATS = ("png", "svg")  # what report.md and report.html can show
MIME = {"png": "image/png", "svg": "image/svg+xml"}


def curves_file(env: str, fmt: str = "png") -> str:
    return f"curves-{env.replace('/', '_')}.{fmt}"


def mse_file(env: str, fmt: str = "png") -> str:
    return f"mse-{env.replace('/', '_')}.{fmt}"


def drift_file(env: str, fmt: str = "png") -> str:
    return f"drift-{env.replace('/', '_')}.{fmt}"


def check_formats(formats: list[str]) -> list[str]:
    """The figure formats asked for, checked, with the one the report pages show first: PNG
    (or SVG) is written too when only PDF is asked for."""
    chosen = [f.strip().lower().lstrip(".") for f in formats if f.strip()]
    bad = [f for f in chosen if f not in FORMATS]
    if bad or not chosen:
        raise EvofeatError(f"unknown figure format {bad[0] if bad else ''!r}: use {', '.join(FORMATS)} (comma-separated)")
    page = next((f for f in chosen if f in PAGE_FORMATS), "png")
    return [page, *(f for f in dict.fromkeys(chosen) if f != page)]


def html(report: Report, out: Path, fmt: str = "png") -> str:
    """The same page as report.md with its figures embedded: one file to send or archive."""
    from markdown_it import MarkdownIt

    def embedded(name: str) -> str:
        return f"data:{MIME[fmt]};base64," + base64.b64encode((out / name).read_bytes()).decode()

    body = MarkdownIt("commonmark").enable("table").render(markdown(report, embedded, fmt))
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:2em auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}"
    )
    head = f"<meta charset='utf-8'><title>evofeat report</title><style>{style}</style>"
    return f"<!DOCTYPE html>\n<html><head>{head}</head><body>\n{body}</body></html>\n"


def write_report(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str],
    allow_mixed: bool = False,
    x: str = "steps",
    formats: list[str] | None = None,
    mse_log: bool | None = None,
    marks: Sequence[int] = (),
) -> list[Path]:
    """Figures (in each of `formats`, default png), report.md and report.html of the experiment
    in `folder`, written to `out`. `mse_log`: the MSE axis logarithmic (True), linear (False), or
    logarithmic where the values span decades (None). `marks`: steps marked on the curves."""
    chosen = check_formats(formats or ["png"])
    report = analyse(folder, allow_mixed, x)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for env in report.envs:
        for fmt in chosen:
            curves = out / curves_file(env.env, fmt)
            draw_curves(env.env, env.grid, env.bands, env.curves, CONFIDENCE, curves, env.xlabel, marks)
            written.append(curves)
            if env.mse:
                draw_mse(env.env, list(STAGES), env.mse, out / mse_file(env.env, fmt), mse_log)
                written.append(out / mse_file(env.env, fmt))
            if env.drift:
                draw_drift(env.env, env.grid, env.drift, out / drift_file(env.env, fmt), env.xlabel)
                written.append(out / drift_file(env.env, fmt))
    (out / "report.md").write_text(markdown(report, lambda name: name, chosen[0]))
    (out / "report.html").write_text(html(report, out, chosen[0]))
    return [*written, out / "report.md", out / "report.html"]
