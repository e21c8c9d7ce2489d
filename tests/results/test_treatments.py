"""docs/reproduction.md's treatment table is what the committed runs hold: each row's medians are
those of the runs' best post-evaluated fitness and end-of-budget extractor error, as metrics.csv
has them."""

import csv
import re
from pathlib import Path

import numpy as np

from helpers import load_script

ROOT = Path(__file__).resolve().parents[2] / "results" / "reproduction"


def load_treatments():
    return load_script(ROOT / "treatments.py")


def last_rows(folder: Path, condition: str) -> list[dict]:
    name = re.compile(f"walker2d-{condition}-s[0-9]+")
    runs = sorted(p for p in folder.glob("*/metrics.csv") if name.fullmatch(p.parent.name))
    return [list(csv.DictReader(path.open()))[-1] for path in runs]


def test_each_committed_treatment_has_a_row_with_its_runs_medians():
    script = load_treatments()
    present = [name for name in script.TREATMENTS if (ROOT / "treatments" / name).is_dir()]
    assert present, "no treatment folder is committed"
    lines = script.table(ROOT / "treatments")
    assert len(lines) == 2 + len(present)
    for name, line in zip(present, lines[2:]):
        cells = [cell.strip() for cell in line.strip("| ").split("|")]
        assert cells[0] == script.TREATMENTS[name]
        frozen, star = (last_rows(ROOT / "treatments" / name, c) for c in ("StS", "StS-star"))
        assert cells[1] == f"{len(frozen)} + {len(star)}"
        for rows, fitness, mse in ((frozen, cells[2], cells[7]), (star, cells[3], cells[8])):
            assert fitness == f"{np.median([float(r['best_post_fitness']) for r in rows]):.2f}"
            assert mse == f"{np.median([float(r['feature_mse_policy']) for r in rows]):.3g}"


def test_each_condition_is_tested_against_the_authors_treatment_on_its_runs_medians():
    script = load_treatments()
    present = [name for name in script.TREATMENTS if (ROOT / "treatments" / name).is_dir()]
    lines = script.against_reference(ROOT / "treatments")
    if "raw5" not in present:
        assert lines == []
        return
    others = [name for name in present if name != "raw5"]
    assert len(lines) == 2 + 2 * len(others)
    for line, (condition, name) in zip(lines[2:], [(c, n) for c in ("StS", "StS-star") for n in others]):
        cells = [cell.strip() for cell in line.strip("| ").split("|")]
        assert cells[1] == script.TREATMENTS[name]
        for folder, cell in ((name, cells[3]), ("raw5", cells[4])):
            rows = last_rows(ROOT / "treatments" / folder, condition)
            assert cell == f"{np.median([float(r['best_post_fitness']) for r in rows]):.2f}"


def test_drift_table_counts_every_star_run_and_its_drifts_are_the_runs_own():
    script = load_treatments()
    present = [name for name in script.TREATMENTS if (ROOT / "treatments" / name).is_dir()]
    lines = script.drift_table(ROOT / "treatments")
    runs = 0
    for name, line in zip(present, lines[2:]):
        cells = [cell.strip() for cell in line.strip("| ").split("|")]
        assert cells[0] == script.TREATMENTS[name]
        stars = [list(csv.DictReader(p.open())) for p in (ROOT / "treatments" / name).glob("walker2d-StS-star-s*/metrics.csv")]
        budget = max(float(rows[-1]["steps"]) for rows in stars)
        late = [float(r["feature_drift"]) for rows in stars for r in rows if float(r["steps"]) >= 0.75 * budget]
        assert min(late) <= float(cells[2]) <= max(late)
        runs += len(stars)
    assert f", {runs} StS" in lines[-1]
