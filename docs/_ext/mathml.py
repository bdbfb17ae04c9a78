"""A MkDocs hook: the math that ``pymdownx.arithmatex`` marks (``$...$``, ``$$...$$``) as MathML,
converted at build time (latex2mathml), which browsers render natively: no script, no font
and nothing fetched, so the offline site shows its formulas."""

from __future__ import annotations

import html
import re

from latex2mathml.converter import convert

INLINE = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)
BLOCK = re.compile(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', re.S)


def mathml(match: re.Match, display: str) -> str:
    return convert(html.unescape(match[1]).strip(), display=display)


def on_page_content(content: str, **kwargs) -> str:
    content = BLOCK.sub(lambda m: mathml(m, "block"), content)
    return INLINE.sub(lambda m: mathml(m, "inline"), content)
