"""The report's figures, drawn like the paper's: best-so-far curves with confidence bands (figures 2
and 4) and boxplots of the extractors' MSE at the start, middle and end of evolution (figure 3).

Inputs are arrays already computed by analysis.statistics; this module only draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any  # matplotlib's Figure, imported only when a figure is drawn

import numpy as np

from evofeat.config import KINDS, Condition

Band = tuple[np.ndarray, np.ndarray, np.ndarray]  # mean, low, high on the step grid
PRETRAINED, CONTINUAL = "black", "tab:red"  # the paper's figure 3: black without *, red with *
DPI = 150  # sharp on a screen and in a printed page
LOG_FROM_DECADES = 1.0  # MSE values spanning a power of ten or more get a log axis by default (a * box is flattened otherwise)
MIN_MSE_WIDTH = 5.5  # inches: the MSE figure's title fits above one panel


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def curve_panels(conditions: Sequence[str]) -> list[list[str]]:
    """Conditions without * and with * in two panels, EtE as the reference in both (figure 2);
    a panel that would show EtE alone is dropped (figure 4 compares EtE and StS* in one)."""
    plain = [c for c in conditions if not Condition.parse(c).continual]
    continual = [c for c in conditions if c == "EtE" or Condition.parse(c).continual]
    return [panel for panel in (plain, continual) if set(panel) - {"EtE"}] or [list(conditions)]


def _color(condition: str) -> str:
    """One colour per extractor, the same for X and X*: they never share a panel."""
    return f"C{KINDS.index(Condition.parse(condition).kind)}"


def draw_curves(
    env: str,
    grid: np.ndarray,
    bands: dict[str, Band],
    runs: dict[str, np.ndarray],
    confidence: float,
    path: Path,
    xlabel: str = "environment steps",
    marks: Sequence[int] = (),
) -> None:
    _save(curves_figure(env, grid, bands, runs, confidence, xlabel, marks), path)


def draw_mse(
    env: str, stages: Sequence[str], values: dict[str, list[np.ndarray]], path: Path, log: bool | None = None
) -> None:
    _save(mse_figure(env, stages, values, log), path)


def draw_drift(env: str, grid: np.ndarray, drift: dict[str, np.ndarray], path: Path, xlabel: str) -> None:
    _save(drift_figure(env, grid, drift, xlabel), path)


# No creation date in SVG and PDF, and SVG ids from a fixed salt: the same runs give the same
# files, so a committed report changes only where its numbers do.
_NO_DATE = {".svg": {"Date": None}, ".pdf": {"CreationDate": None}}


def _save(fig: Any, path: Path) -> None:
    with _pyplot().rc_context({"svg.hashsalt": "evofeat"}):
        fig.savefig(path, dpi=DPI, metadata=_NO_DATE.get(path.suffix))
    _pyplot().close(fig)


def curves_figure(
    env: str, grid: np.ndarray, bands: dict[str, Band], runs: dict[str, np.ndarray], confidence: float, xlabel: str,
    marks: Sequence[int] = (),
) -> Any:
    """One panel per group of curve_panels, on one y axis so panels compare at a glance. A
    condition with a band (non-NaN low and high) is drawn as its mean and band; one without (too
    few runs for a bootstrap band, see analysis.report) as its mean and each of its `runs`
    (runs × grid), thin. `marks`: x values (earlier budgets, say) drawn as dashed vertical lines."""
    plt = _pyplot()
    panels = curve_panels(list(bands))
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(8, 3.6 * len(panels)), sharex=True, sharey=True, squeeze=False, layout="constrained"
    )
    for ax, panel in zip(axes[:, 0], panels):
        for condition in panel:
            mean, low, high = bands[condition]
            if np.isfinite(low).any():
                ax.fill_between(grid, low, high, color=_color(condition), alpha=0.2, linewidth=0)
                label = f"{condition} (n={len(runs[condition])})"
            else:
                for curve in runs[condition]:
                    ax.plot(grid, curve, color=_color(condition), linewidth=0.7, alpha=0.45)
                label = f"{condition} (n={len(runs[condition])}: the runs, too few for a band)"
            ax.plot(grid, mean, color=_color(condition), label=label, linewidth=1.5)
        for mark in marks:
            ax.axvline(mark, color="0.35", linestyle="--", linewidth=0.9)
            ax.annotate(f"{mark:,}", (mark, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -3),
                        textcoords="offset points", ha="left", va="top", fontsize=7, color="0.35")
        ax.set_ylabel("best fitness so far")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
        if len(panels) > 1:
            continual = any(Condition.parse(c).continual for c in panel)
            ax.set_title("extractor trained during evolution (*)" if continual else "extractor pre-trained only", fontsize=10)
    banded = any(np.isfinite(low).any() for _, low, _ in bands.values())
    shown = f"mean and {confidence:.0%} bootstrap band of the mean" if banded else "mean and each run"
    fig.suptitle(f"{env}: post-evaluated best so far, {shown}")
    axes[-1, 0].set_xlabel(xlabel)
    return fig


def spans_decades(values: dict[str, list[np.ndarray]], decades: float = LOG_FROM_DECADES) -> bool:
    """Whether the positive values span at least `decades` powers of ten: on a linear axis the
    small ones (a * condition's, often) would be flattened against zero."""
    positive = np.concatenate([v[np.isfinite(v) & (v > 0)] for stages in values.values() for v in stages] or [np.empty(0)])
    return positive.size > 1 and np.log10(positive.max() / positive.min()) >= decades


def mse_figure(env: str, stages: Sequence[str], values: dict[str, list[np.ndarray]], log: bool | None = None) -> Any:
    """values[condition][k]: feature_mse_policy of the condition's runs at stages[k]. One panel per
    extractor; at each stage the condition without * (black) beside its * twin (red). `log`: a
    logarithmic MSE axis; None: when the values span LOG_FROM_DECADES decades or more."""
    plt = _pyplot()
    log = spans_decades(values) if log is None else log
    kinds = list(dict.fromkeys(Condition.parse(c).kind for c in values))
    width = max(3.2 * len(kinds) + 0.8, MIN_MSE_WIDTH)  # room for the title above a single panel
    fig, axes = plt.subplots(1, len(kinds), figsize=(width, 3.6), squeeze=False, layout="constrained")
    for ax, kind in zip(axes[0], kinds):
        for offset, condition, color in ((-0.18, kind, PRETRAINED), (0.18, f"{kind}*", CONTINUAL)):
            if condition not in values:
                continue
            data = [v[np.isfinite(v)] for v in values[condition]]
            shown = [k for k, v in enumerate(data) if v.size]
            parts = ax.boxplot(
                [data[k] for k in shown], positions=[k + offset for k in shown], widths=0.3,
                patch_artist=False, manage_ticks=False,
            )
            for element in ("boxes", "whiskers", "caps", "medians", "fliers"):
                plt.setp(parts[element], color=color)
            ax.plot([], [], color=color, label=condition)
        ax.set_xticks(range(len(stages)), stages)
        ax.set_title(kind)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    axes[0, 0].set_ylabel("MSE on the centroid's data" + (" (log scale)" if log else ""))
    fig.suptitle(f"{env}: feature extractor error during evolution")
    return fig


def drift_figure(env: str, grid: np.ndarray, drift: dict[str, np.ndarray], xlabel: str) -> Any:
    """drift[condition]: each run's feature_drift (runs × grid), drawn thin, and their median, on a
    log axis: a generation's move of the features spans decades as training settles."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.6), layout="constrained")
    for condition, curves in drift.items():
        for curve in curves:
            ax.plot(grid, curve, color=_color(condition), linewidth=0.6, alpha=0.35)
        reached = np.isfinite(curves).all(axis=0)
        median = np.where(reached, np.median(np.where(reached, curves, 0.0), axis=0), np.nan)
        ax.plot(grid, median, color=_color(condition), linewidth=1.5, label=f"{condition} (n={len(curves)}, median)")
    ax.set_yscale("log")
    ax.set_ylabel("feature drift per generation")
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{env}: how far each generation's training moves the features")
    return fig
