"""The input ablation's tables (`evofeat report FOLDER... --inputs`, docs/reproduction.md) are what
the committed runs hold: each cell is a condition under one input treatment, read from its runs'
config.toml, and its median is those runs' final best post-evaluated fitness as metrics.csv has it."""

import csv
from pathlib import Path

import numpy as np
import pytest
import tomllib

from evofeat.api import inputs_table

ROOT = Path(__file__).resolve().parents[2] / "results" / "reproduction"
ABLATIONS = {  # each environment's folders: the grid, then its new cells
    "racecar": ["racecar", "racecar-running", "racecar-raw5"],
    "halfcheetah": ["halfcheetah", "halfcheetah-running", "halfcheetah-raw5"],
}


def medians_by_cell(folders: list[Path]) -> dict[tuple[str, str], str]:
    """Each (condition, treatment)'s median final best and its runs, as the table writes them."""
    finals: dict[tuple[str, str], list[float]] = {}
    for folder in folders:
        for config_path in sorted(folder.glob("*/config.toml")):
            config = tomllib.loads(config_path.read_text())
            policy, scale = config["policy"], config["policy"]["input_scale"]
            treatment = {"raw": "raw", "running": "running statistics"}[policy["input"]] + (f" × {scale:g}" if scale != 1 else "")
            condition = config["run"]["condition"].replace("*", "\\*")
            rows = list(csv.DictReader((config_path.parent / "metrics.csv").open()))
            finals.setdefault((condition, treatment), []).append(float(rows[-1]["best_post_fitness"]))
    return {key: f"{np.median(values):.4g} ({len(values)})" for key, values in finals.items()}


@pytest.mark.parametrize("env", ABLATIONS)
def test_each_cell_is_its_runs_median(env):
    folders = [ROOT / name for name in ABLATIONS[env] if any((ROOT / name).glob("*/config.toml"))]
    lines = inputs_table(*folders).splitlines()
    header = [cell.strip() for cell in lines[2].strip("| ").split("|")]
    assert lines[0].startswith(f"**{env}**") and header[0] == "condition"
    expected = medians_by_cell(folders)
    seen = {}
    for line in lines[4 : lines.index("", 4)]:
        condition, *cells = [cell.strip() for cell in line.strip("| ").split("|")]
        seen |= {(condition, treatment): cell for treatment, cell in zip(header[1:], cells) if cell != "–"}
    assert seen == expected


def test_a_folder_named_twice_counts_its_runs_once():
    assert inputs_table(ROOT / "racecar", ROOT / "racecar") == inputs_table(ROOT / "racecar")
