"""The documentation's option tables, generated from the options' declarations.

    .venv/bin/python scripts/option_tables.py            # print the tables
    .venv/bin/python scripts/option_tables.py --write    # put them into the pages in place

A table stands between ``<!-- options: SECTION -->`` and ``<!-- /options -->`` in README.md or
a page under docs/ (docs/guide/scenarios.md and docs/guide/closed-loop.md hold them);
``tests/test_readme.py`` checks that they are the generated ones.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from sphere_rotors.app.markdown import options_table
from sphere_rotors.simulation.scenario import SECTIONS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
BLOCK = re.compile(r"(<!-- options: (\w+) -->\n)(.*?)(<!-- /options -->)", re.S)


def tables() -> dict[str, str]:
    """Section name → its Markdown table (one line per option)."""
    return {name: "\n".join(options_table(cls)) + "\n" for name, cls in SECTIONS.items()}


def with_tables(text: str) -> str:
    """``text`` with every options block replaced by the generated table."""
    generated = tables()
    return BLOCK.sub(lambda m: m.group(1) + generated[m.group(2)] + m.group(4), text)


def pages() -> list[Path]:
    """The Markdown files that may hold option tables: README.md and every page under docs/."""
    return [README, *sorted(DOCS.rglob("*.md"))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help="update the pages in place")
    args = ap.parse_args(argv)
    if not args.write:
        for name, text in tables().items():
            print(f"[{name}]\n\n{text}")
        return 0
    for page in pages():
        text = page.read_text(encoding="utf-8")
        if BLOCK.search(text):
            page.write_text(with_tables(text), encoding="utf-8")
            print(f"{page}: {len(BLOCK.findall(text))} option tables written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
