"""Numbers and tables as people read them: the one formatter of every Markdown report (the run
report, the validation table, the campaign report, the recording's description, the
reproduction report and the option tables of the docs)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from ..planning.schema import options_of

#: Column alignments of :func:`table`: left, right, centre.
_RULES = {"l": "---", "r": "---:", "c": ":---:"}


def fmt(value: Any, spec: str | None = None, *, missing: str = "none") -> str:
    """A value as text.

    Numbers with the format ``spec`` (``".2e"``, ``".3g"``, ...) or, by default, with 4 significant
    digits, scientific outside [1e-3, 1e5) (0.02100000000000003 → 0.021, 1.2583e-06 →
    1.26e-06) and integers as they are; NaN and infinities as ``-``; ``None`` and the empty
    string as ``missing``; lists and tuples as ``(a, b, ...)`` of their formatted items; anything
    else (booleans included) as ``str``.
    """
    if value is None or (isinstance(value, str) and value == ""):
        return missing
    if isinstance(value, list | tuple):
        return "(" + ", ".join(fmt(v, spec, missing=missing) for v in value) + ")"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return "-"
    if spec is not None:
        return format(value, spec)
    if isinstance(value, int):
        return str(value)
    if value == 0.0:
        return "0"
    if 1e-3 <= abs(value) < 1e5:
        return f"{value:.4g}"
    return f"{value:.2e}"


def clip(text: str, limit: int) -> str:
    """``text`` cut to at most ``limit`` characters at the end of a clause ("; " or ", ") or,
    failing that, of a word, never inside a number; "…" marks the cut."""
    if len(text) <= limit:
        return text
    head = text[: max(limit - 1, 0)]
    for sep in ("; ", ", ", " "):
        cut = head.rfind(sep)
        if cut > limit // 3:
            return head[:cut].rstrip(" ;,") + " …"
    return head.rstrip() + "…"


def row(cells: Iterable[Any]) -> str:
    """One Markdown table row of ``cells`` (their ``str``; an empty cell stays narrow)."""
    return "|" + "|".join(f" {c} " if str(c) else " " for c in cells) + "|"


def table(header: Sequence[Any], rows: Iterable[Sequence[Any]], align: str = "") -> list[str]:
    """A Markdown table as lines: the header, the rule and the rows. ``align`` has one letter per
    column, ``l``, ``r`` or ``c`` (default: all left)."""
    rules = [_RULES[a] for a in align.ljust(len(header), "l")]
    return [row(header), "|" + "|".join(rules) + "|", *(row(r) for r in rows)]


def options_table(cls: type) -> list[str]:
    """The Markdown table of an options class, read from its declarations (the option tables of
    the docs are these; ``scripts/option_tables.py`` writes them)."""
    rows = []
    for o in options_of(cls):
        kind = f"{o.kind} or none" if o.optional else o.kind
        choices = " \\| ".join(f"`{c}`" for c in o.choices) if o.choices else ""
        help_ = (f"{o.group}: {o.help}" if o.group else o.help).replace("|", "\\|")
        shown = str(o.default).lower() if o.kind == "bool" else o.default
        if o.kind == "vector" and o.default is not None:
            shown = "[" + ", ".join(f"{v:g}" for v in o.default) + "]"
        default = "none" if o.default is None else f"`{shown}`"
        rows.append((f"`{o.name}`", kind, default, choices or o.interval, o.unit, help_))
    return table(("key", "type", "default", "values", "unit", "meaning"), rows)
