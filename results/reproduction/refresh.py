"""Regenerate what the repository's pages say about the committed runs, after collect.sh:

    python results/reproduction/refresh.py

- every block `<!-- claims: FOLDER [FOLDER ...] [--at STEPS,...] -->` ... `<!-- /claims -->` of
  README.md and docs/*.md becomes `evofeat report FOLDER [FOLDER ...] --claims [--at STEPS,...]`
  again;
- every block `<!-- treatments: FOLDER -->` ... `<!-- /treatments -->` becomes treatments.py's
  tables of FOLDER, every `<!-- seeds: FOLDER -->` block seeds.py's and every
  `<!-- walltimes: FOLDER -->` block walltimes.py's, and every `<!-- inputs: FOLDER FOLDER ... -->`
  block `evofeat report FOLDER FOLDER ... --inputs`;
- every committed report under results/reproduction/ (a `report/` folder beside the runs) is
  written again, in the figure formats it holds.

tests/results checks that the pages and reports are what this gives, so a results commit cannot
leave stale numbers behind.
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
from pathlib import Path

from evofeat.analysis.report import PAGE_FORMATS, write_report
from evofeat.api import claims_table, inputs_table
from evofeat.errors import EvofeatError

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
# a block's text may be empty, as a new block is: its end marker then follows the start's line
BLOCK = re.compile(r"(<!-- (claims|treatments|seeds|walltimes|inputs): (\S+(?: \S+)*) -->\n)(.*?)\n?(<!-- /\2 -->)", re.S)


def _script(name: str):
    """One of the scripts beside this one, as a module."""
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def block_text(kind: str, folders: str) -> str:
    """A block's text; a claims or inputs block may name several folders, the others one."""
    if kind == "claims":
        words = folders.split()
        at = [int(b) for b in words.pop(words.index("--at") + 1).split(",")] if "--at" in words else []
        return claims_table(*(REPO / folder for folder in words if folder != "--at"), at=at)
    if kind == "inputs":
        return inputs_table(*(REPO / folder for folder in folders.split()))
    if kind in ("treatments", "seeds"):
        return _script(kind).tables(REPO / folders)
    return _script("walltimes").table(REPO / folders)


def refreshed(text: str) -> str:
    """`text` with each of its blocks computed again from its folder."""
    return BLOCK.sub(lambda m: m[1] + block_text(m[2], m[3]) + "\n" + m[5], text)


def pages() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def reports() -> list[Path]:
    """The committed report folders of the reproduction's grids."""
    return sorted(p.parent for p in HERE.glob("**/report/report.md"))


def write_again(report: Path) -> None:
    formats = [f for f in PAGE_FORMATS if any(report.glob(f"*.{f}"))] or ["png"]
    cwd = Path.cwd()
    os.chdir(REPO)  # report.md names its folder as given: relative to the repository
    try:
        write_report(report.parent.relative_to(REPO), report.relative_to(REPO), formats=formats)
    finally:
        os.chdir(cwd)


if __name__ == "__main__":
    try:
        for page in pages():
            text = page.read_text()
            if (new := refreshed(text)) != text:
                page.write_text(new)
                print(f"wrote {page.relative_to(REPO)}")
        for report in reports():
            write_again(report)
            print(f"wrote {report.relative_to(REPO)}")
    except (EvofeatError, OSError) as error:
        sys.exit(f"refresh.py: {error}")
