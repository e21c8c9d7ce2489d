"""docs/reproduction.md's racecar input check is what the committed runs hold: each group is a
condition under one input treatment, read from its runs' config.toml, and each row's medians are
those groups' final best post-evaluated fitness as metrics.csv has them."""

import csv
from pathlib import Path

import numpy as np
import pytest
import tomllib

from helpers import load_script

ROOT = Path(__file__).resolve().parents[2] / "results" / "reproduction"
FOLDERS = [ROOT / "racecar", ROOT / "racecar-running"]


def medians_by_group() -> dict[str, str]:
    """Each (condition, treatment) group's median final best, by the label inputs.py gives it, for
    the groups of 2 runs or more (a test needs them)."""
    finals: dict[str, list[float]] = {}
    for folder in FOLDERS:
        for config_path in sorted(folder.glob("*/config.toml")):
            config = tomllib.loads(config_path.read_text())
            policy, scale = config["policy"], config["policy"]["input_scale"]
            treatment = {"raw": "raw", "running": "running statistics"}[policy["input"]] + (f" × {scale:g}" if scale != 1 else "")
            condition = config["run"]["condition"].replace("*", "\\*")
            last = list(csv.DictReader((config_path.parent / "metrics.csv").open()))[-1]
            finals.setdefault(f"{condition} ({treatment})", []).append(float(last["best_post_fitness"]))
    return {name: f"{np.median(values):.4g}" for name, values in finals.items() if len(values) >= 2}


def test_every_pair_of_groups_is_a_row_with_its_runs_medians():
    present = [f for f in FOLDERS if any(f.glob("*/config.toml"))]
    if not present:
        pytest.skip("no racecar run is committed")
    medians = medians_by_group()
    lines = load_script(ROOT / "inputs.py").tables(*present).splitlines()
    assert len(lines) == 2 + len(medians) * (len(medians) - 1) // 2
    seen = set()
    for line in lines[2:]:
        cells = [cell.strip() for cell in line.strip("| ").split("|")]
        later, earlier = cells[0].split(" vs ")
        assert cells[1] == f"{medians[later]} vs {medians[earlier]}"
        seen |= {later, earlier}
    assert seen == medians.keys()


def test_a_folder_named_twice_counts_its_runs_once():
    script = load_script(ROOT / "inputs.py")
    assert script.tables(ROOT / "racecar", ROOT / "racecar") == script.tables(ROOT / "racecar")
