"""The documentation's sources are well formed: a stray fence turned the rest of a page into
one code block (docs/cli.md, "Sweeps" included) while `mkdocs build --strict` passed."""

from __future__ import annotations

import html
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize("page", sorted(DOCS.rglob("*.md")), ids=lambda p: str(p.relative_to(DOCS)))
def test_every_code_fence_is_closed(page):
    fences = [n for n, line in enumerate(page.read_text().splitlines(), 1)
              if line.lstrip().startswith("```")]  # fmt: skip
    assert len(fences) % 2 == 0, f"{page}: the fence on line {fences[-1]} is never closed"


def api_entries() -> set[str]:
    return {
        line.removeprefix(":::").strip()
        for page in (DOCS / "api").glob("*.md")
        for line in page.read_text().splitlines()
        if line.startswith(":::")
    }


def test_every_registered_basis_learner_and_task_has_an_api_entry():
    from okbc.agents import LEARNERS
    from okbc.bases import BASES
    from okbc.envs import TASKS

    entries = api_entries()
    # each is shown with its module, whose docstring describes the method (its equations)
    for cls in [*BASES.values(), *LEARNERS.values(), *TASKS.values()]:
        assert cls.__module__ in entries, f"{cls.__name__}'s module has no API entry"


ROLE = re.compile(r":(?:class|meth|func|mod|data|attr|exc|obj):`")
HEADING = re.compile(r"^(#{2,4}) (.+)$")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site as `make docs` builds it (strict: a broken reference fails)."""
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(out)],
        cwd=DOCS.parent, capture_output=True, text=True, timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def page_html(site, page: Path) -> str:
    relative = page.relative_to(DOCS).with_suffix("")
    folder = site if relative.name == "index" and relative.parent == Path() else site / relative
    return html.unescape((folder / "index.html").read_text()) if folder.is_dir() else ""


def test_no_raw_sphinx_role_reaches_a_page(site):
    raw = {str(p.relative_to(site)): ROLE.findall(p.read_text()) for p in site.rglob("*.html")}
    assert not {page: found for page, found in raw.items() if found}


def test_every_heading_of_a_page_renders_as_one(site):
    """A stray fence hides the headings after it inside a code block."""
    for page in sorted(DOCS.rglob("*.md")):
        text = page_html(site, page)
        if not text:
            continue  # excluded from the site
        fenced = False
        for line in page.read_text().splitlines():
            fenced ^= line.lstrip().startswith("```")
            match = HEADING.match(line)
            if match and not fenced:
                level, title = len(match[1]), match[2].strip()
                words = re.escape(title.split("`")[0].split("[")[0].strip()[:30])
                assert re.search(rf"<h{level}[^>]*>[^<]*{words}", text), (page.name, title)
        for block in re.findall(r"<pre.*?</pre>", text, re.S):  # what a stray fence swallows
            code = re.sub(r"<[^>]+>", "", block)
            assert not re.search(r"^#{2,4} [A-Z]", code, re.M), (page.name, code[:200])


def test_the_site_fetches_nothing_from_the_network(site):
    """No script, stylesheet, font, image or frame from another host (links a reader follows,
    <a href>, are not fetches)."""
    fetch = re.compile(
        r"""<(?:script|link|img|iframe|source|video|audio)\b[^>]*\b(?:src|href)=["']?(?:https?:)?//"""
        r"""|url\(["']?(?:https?:)?//|@import\s+["'](?:https?:)?//""",
        re.I,
    )
    fetching = {
        str(path.relative_to(site)): fetch.findall(path.read_text(errors="replace"))[:3]
        for path in [*site.rglob("*.html"), *site.rglob("*.css")]
    }
    assert not {page: found for page, found in fetching.items() if found}


def test_api_cross_references_are_links(site):
    agents = (site / "api" / "agents" / "index.html").read_text()
    # LinearAgent.load's docstring says :meth:`save`: resolved in its class, a link
    assert re.search(r'written by <a [^>]*href="#okbc\.agents\.base\.LinearAgent\.save"', agents)
