"""The documentation's sources are well formed: a stray fence turned the rest of a page into
one code block (docs/cli.md, "Sweeps" included) while `mkdocs build --strict` passed."""

from __future__ import annotations

from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize("page", sorted(DOCS.rglob("*.md")), ids=lambda p: str(p.relative_to(DOCS)))
def test_every_code_fence_is_closed(page):
    fences = [n for n, line in enumerate(page.read_text().splitlines(), 1)
              if line.lstrip().startswith("```")]  # fmt: skip
    assert len(fences) % 2 == 0, f"{page}: the fence on line {fences[-1]} is never closed"
