"""A Griffe extension: okbc's docstrings' Sphinx roles (``:class:`~okbc.x.Y```, ``:meth:`save```)
as mkdocstrings cross-references, resolved where the docstring is.

A role's target is resolved in the scope of the object whose docstring holds it (its module,
its class, their imports: Griffe's ``resolve``), then tried as a full path; the role becomes an
optional autoref, a link wherever the target has a page, plain code where it has none (a
private kernel). Without this, the API pages showed 38 roles as raw text.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|meth|func|mod|data|attr|exc|obj):`(?P<tilde>~?)(?P<target>[^`]+)`")


def resolved(obj: griffe.Object, target: str) -> str | None:
    """The full path of ``target`` as seen from ``obj``'s docstring, or None."""
    head, _, rest = target.partition(".")
    for scope in (obj, *(p for p in iter_parents(obj))):
        try:
            path = scope.resolve(head)
        except (griffe.NameResolutionError, AttributeError, KeyError):
            continue
        return f"{path}.{rest}" if rest else path
    return target if target.startswith("okbc") else None


def iter_parents(obj: griffe.Object):
    parent = obj.parent
    while parent is not None:
        yield parent
        parent = parent.parent


class SphinxRoles(griffe.Extension):
    def on_object(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is None or ":" not in obj.docstring.value:
            return

        def link(match: re.Match) -> str:
            target = match["target"].removesuffix("()")
            shown = target.rsplit(".", 1)[-1] if match["tilde"] else target
            path = resolved(obj, target)
            if path is None:
                return f"`{shown}`"
            return f'<autoref identifier="{path}" optional><code>{shown}</code></autoref>'

        obj.docstring.value = ROLE.sub(link, obj.docstring.value)
