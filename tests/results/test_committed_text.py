"""What the repository says about its results is what its runs hold today: every committed
report.md is what `evofeat report` writes from the runs beside it, every claims table of the
README and docs/ is what `evofeat report FOLDER --claims` prints, and docs/reproduction.md holds
the tables that results/reproduction/treatments.py computes. A results commit that does not
regenerate them fails here instead of leaving stale numbers in the docs."""

import importlib.util
import re
from pathlib import Path

import pytest

from evofeat.analysis.report import analyse, markdown
from evofeat.api import claims_table

REPO = Path(__file__).resolve().parents[2]
HEADER = "# evofeat report: "


def committed_reports() -> list[Path]:
    return sorted((REPO / "results").glob("**/report.md"))


@pytest.mark.parametrize("report", committed_reports(), ids=lambda p: str(p.parent.relative_to(REPO)))
def test_committed_report_is_what_todays_report_writes_from_its_runs(monkeypatch, report):
    committed = report.read_text()
    folder = committed.partition("\n")[0].removeprefix(HEADER)
    monkeypatch.chdir(REPO)  # the header names the folder as the command was given it
    assert markdown(analyse(folder), lambda name: name, "png") == committed


def test_reproduction_page_holds_the_treatment_tables_of_the_committed_runs():
    path = REPO / "results" / "reproduction" / "treatments.py"
    spec = importlib.util.spec_from_file_location("treatments", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    page = (REPO / "docs" / "reproduction.md").read_text()
    held = page.partition(script.BEGIN + "\n")[2].partition("\n" + script.END)[0]
    assert held == script.tables(path.parent / "treatments")


CLAIMS_BLOCK = re.compile(r"<!-- claims: (\S+) -->\n(.*?)\n<!-- /claims -->", re.S)


def claims_blocks() -> list[tuple[str, str, str]]:
    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    return [(p.name, *m.groups()) for p in pages for m in CLAIMS_BLOCK.finditer(p.read_text())]


def test_the_readme_holds_a_claims_table():
    assert any(page == "README.md" for page, _, _ in claims_blocks())


@pytest.mark.parametrize("page, folder, held", claims_blocks(), ids=lambda v: v if "\n" not in v else "table")
def test_each_claims_table_of_the_pages_is_what_its_folder_gives_today(page, folder, held):
    assert held == claims_table(REPO / folder)
