"""What a newcomer reads first holds: the README stays a front door that names every page of the
site, the docs say what the code does about refused environments, the site can be served on
localhost, and the API page names what a user imports."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from evofeat.envs.make import env_dimensions
from evofeat.errors import EvofeatError
from evofeat.es import STRATEGIES

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def site_pages() -> list[str]:
    """The pages of mkdocs.yml's navigation, as docs/PAGE."""
    nav = (ROOT / "mkdocs.yml").read_text().partition("\nnav:\n")[2].partition("\nvalidation:")[0]
    return [f"docs/{page}" for page in re.findall(r":\s*([\w-]+\.md)\s*$", nav, re.M)]


def test_the_readme_is_a_front_door_that_names_every_page_of_the_site():
    assert len(README.splitlines()) <= 150
    table = README.partition("## Documentation")[2]
    missing = [page for page in site_pages() if f"]({page})" not in table]
    assert len(site_pages()) >= 13 and not missing, f"the README's docs table leaves out {missing}"


def test_the_site_is_served_on_localhost_and_the_readme_says_how():
    makefile = (ROOT / "Makefile").read_text()
    serve = makefile.partition("\ndocs-serve:")[2].partition("\n\n")[0]
    assert "mkdocs serve --dev-addr 127.0.0.1:" in serve
    assert "make docs-serve" in README and "make docs-serve" in (ROOT / "docs" / "index.md").read_text()


def test_the_api_page_names_what_a_user_imports_and_every_strategy():
    page = (ROOT / "docs" / "api.md").read_text()
    assert "show_root_full_path: false" in (ROOT / "mkdocs.yml").read_text()  # `train`, not `evofeat.api.train`
    assert "`evofeat.train`" in page
    documented = set(re.findall(r"^::: evofeat\.es\.[\w.]*\.(\w+)$", page, re.M))
    assert {cls.__name__ for cls in STRATEGIES.values()} <= documented


def test_the_usage_pages_refused_environment_is_refused_and_cartpole_is_not():
    page = (ROOT / "docs" / "usage.md").read_text()
    refused = re.search(r"whose observations are not a Box.*?\(`([\w-]+-v\d+)`", page, re.S).group(1)
    with pytest.raises(EvofeatError, match="needs a Box observation space"):
        env_dimensions(refused)
    assert env_dimensions("CartPole-v1") == (4, 2)


def test_long_commands_wrap_on_the_site_rather_than_clip():
    """Code blocks of the home, usage and reproduction pages hold lines of 100-200 characters; at
    1280 px a block shows about 83, so the site's stylesheet wraps them."""
    assert "- stylesheets/extra.css" in (ROOT / "mkdocs.yml").read_text()
    css = (ROOT / "docs" / "stylesheets" / "extra.css").read_text()
    assert re.search(r"\.md-typeset pre > code \{[^}]*white-space: pre-wrap", css)
