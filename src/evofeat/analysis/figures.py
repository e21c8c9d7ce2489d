"""The report's figures, drawn like the paper's: best-so-far curves with confidence bands (figures 2
and 4) and boxplots of the extractors' MSE at the start, middle and end of evolution (figure 3).

Inputs are arrays already computed by analysis.statistics; this module only draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from evofeat.config import KINDS, Condition

Band = tuple[np.ndarray, np.ndarray, np.ndarray]  # mean, low, high on the step grid
PRETRAINED, CONTINUAL = "black", "tab:red"  # the paper's figure 3: black without *, red with *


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
    env: str, grid: np.ndarray, bands: dict[str, Band], confidence: float, path: Path, xlabel: str = "environment steps"
) -> None:
    plt = _pyplot()
    panels = curve_panels(list(bands))
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.6 * len(panels)), sharex=True, squeeze=False)
    for ax, panel in zip(axes[:, 0], panels):
        for condition in panel:
            mean, low, high = bands[condition]
            ax.plot(grid, mean, color=_color(condition), label=condition, linewidth=1.5)
            ax.fill_between(grid, low, high, color=_color(condition), alpha=0.2, linewidth=0)
        ax.set_ylabel("best fitness so far")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
        if len(panels) > 1:
            continual = any(Condition.parse(c).continual for c in panel)
            ax.set_title("extractor trained during evolution (*)" if continual else "extractor pre-trained only", fontsize=10)
    fig.suptitle(f"{env}: post-evaluated best so far, mean and {confidence:.0%} bootstrap band of the mean")
    axes[-1, 0].set_xlabel(xlabel)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_mse(env: str, stages: Sequence[str], values: dict[str, list[np.ndarray]], path: Path) -> None:
    """values[condition][k]: feature_mse_policy of the condition's runs at stages[k]. One panel per
    extractor; at each stage the condition without * (black) beside its * twin (red)."""
    plt = _pyplot()
    kinds = list(dict.fromkeys(Condition.parse(c).kind for c in values))
    fig, axes = plt.subplots(1, len(kinds), figsize=(3.2 * len(kinds) + 0.8, 3.6), squeeze=False)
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
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    axes[0, 0].set_ylabel("MSE on the centroid's data")
    fig.suptitle(f"{env}: feature extractor error during evolution")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
