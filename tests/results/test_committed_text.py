"""What the repository says about its results is what its runs hold today: every committed
report.md is what `evofeat report` writes from the runs beside it, and every generated block of
the README and docs/ (the claims tables, `evofeat report FOLDER --claims`, and the treatment
tables of results/reproduction/treatments.py) is what results/reproduction/refresh.py computes
from the committed runs. A results commit that does not refresh them fails here instead of
leaving stale numbers in the docs."""

from pathlib import Path

import pytest

from evofeat.analysis.report import analyse, markdown
from helpers import load_script

REPO = Path(__file__).resolve().parents[2]
HEADER = "# evofeat report: "


def load_refresh():
    return load_script(REPO / "results" / "reproduction" / "refresh.py")


@pytest.mark.parametrize("report", sorted((REPO / "results").glob("**/report.md")), ids=lambda p: str(p.parent.relative_to(REPO)))
def test_committed_report_is_what_todays_report_writes_from_its_runs(monkeypatch, report):
    committed = report.read_text()
    folder = committed.partition("\n")[0].removeprefix(HEADER)
    monkeypatch.chdir(REPO)  # the header names the folder as the command was given it
    assert markdown(analyse(folder), lambda name: name, "png") == committed


def test_the_readme_has_a_claims_table_and_the_reproduction_page_the_treatment_tables():
    refresh = load_refresh()
    kinds = {(page.name, m[2]) for page in refresh.pages() for m in refresh.BLOCK.finditer(page.read_text())}
    assert {("README.md", "claims"), ("reproduction.md", "treatments")} <= kinds


@pytest.mark.parametrize("page", load_refresh().pages(), ids=lambda p: p.name)
def test_each_generated_block_of_the_pages_is_what_the_committed_runs_give_today(page):
    text = page.read_text()
    assert load_refresh().refreshed(text) == text


@pytest.mark.parametrize("page", load_refresh().pages(), ids=lambda p: p.name)
def test_each_claims_table_has_the_command_that_gives_it_on_its_page(page):
    text = page.read_text()
    words = " ".join(text.split())  # a command may wrap across lines
    for m in load_refresh().BLOCK.finditer(text):
        if m[2] == "claims":  # FOLDER ... [--at STEPS,...]: the command puts --claims before --at
            folders, at, budgets = m[3].partition(" --at ")
            assert f"evofeat report {folders} --claims{at}{budgets}" in words


def test_a_new_empty_block_is_filled_without_taking_the_text_after_it():
    """A block written as its two markers alone, as a new page section starts it, is filled, and the
    text up to the next block stays."""
    seeds = "<!-- seeds: results/reproduction/halfcheetah -->\n<!-- /seeds -->"
    text = f"{seeds}\n\nprose between\n\n{seeds}\n"
    filled = load_refresh().refreshed(text)
    table = load_refresh().block_text("seeds", "results/reproduction/halfcheetah")
    block = f"<!-- seeds: results/reproduction/halfcheetah -->\n{table}\n<!-- /seeds -->"
    assert filled == f"{block}\n\nprose between\n\n{block}\n"
    assert load_refresh().refreshed(filled) == filled
