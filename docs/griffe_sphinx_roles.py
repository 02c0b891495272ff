"""A Griffe extension: the docstrings' Sphinx roles (``:func:`~a.b.c```) as links of the API
reference. mkdocstrings renders docstrings as Markdown, where a role would show as literal
text; each becomes an optional cross-reference (plain code when the target is not on the site,
e.g. numpy or a private helper)."""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(func|meth|class|data|attr|mod|exc|obj|const):`(~?)([^`<>]+)`")
CALLABLE = {"func", "meth"}


def _lookup(collection: Any, path: str) -> Any:
    try:
        return collection.get_member(path)
    except (KeyError, ValueError, AttributeError, griffe.AliasResolutionError):
        return None


def _resolve(obj: griffe.Object, target: str, collection: Any) -> str:
    """The full path of ``target`` as Sphinx would find it from ``obj``'s docstring."""
    target = target.lstrip(".")
    scopes = [""]
    scope: Any = obj
    while scope is not None:  # the object itself, its class, module, parent packages
        scopes.append(scope.path + ".")
        scope = scope.parent
    for prefix in scopes:
        found = _lookup(collection, prefix + target)
        if found is not None:
            try:
                return str(found.final_target.path if found.is_alias else found.path)
            except griffe.AliasResolutionError:
                return prefix + target
    return target


class SphinxRoles(griffe.Extension):
    """Rewrite the roles of every docstring of the package once it is loaded."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        collection = loader.modules_collection
        stack: list[griffe.Object] = [pkg]
        while stack:
            obj = stack.pop()
            for member in obj.members.values():
                if not member.is_alias:
                    stack.append(member)  # type: ignore[arg-type]
            if obj.docstring is not None:
                obj.docstring.value = ROLE.sub(
                    lambda m, o=obj: self._link(o, m, collection), obj.docstring.value
                )

    @staticmethod
    def _link(obj: griffe.Object, m: re.Match[str], collection: Any) -> str:
        role, short, target = m.groups()
        text = target.rsplit(".", 1)[-1] if short else target
        if role in CALLABLE and not text.endswith(")"):
            text += "()"
        ident = _resolve(obj, target, collection)
        return (f'<autoref identifier="{html.escape(ident)}" optional>'
                f"<code>{html.escape(text)}</code></autoref>")  # fmt: skip
