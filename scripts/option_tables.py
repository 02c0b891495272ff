"""The README's option tables, generated from the options' declarations.

    .venv/bin/python scripts/option_tables.py            # print the tables
    .venv/bin/python scripts/option_tables.py --write    # put them into README.md in place

A table stands between ``<!-- options: SECTION -->`` and ``<!-- /options -->``;
``tests/test_readme.py`` checks that the README's are the generated ones.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from sphere_rotors.app.markdown import options_table
from sphere_rotors.simulation.scenario import SECTIONS

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCK = re.compile(r"(<!-- options: (\w+) -->\n)(.*?)(<!-- /options -->)", re.S)


def tables() -> dict[str, str]:
    """Section name → its Markdown table (one line per option)."""
    return {name: "\n".join(options_table(cls)) + "\n" for name, cls in SECTIONS.items()}


def with_tables(text: str) -> str:
    """``text`` with every options block replaced by the generated table."""
    generated = tables()
    return BLOCK.sub(lambda m: m.group(1) + generated[m.group(2)] + m.group(4), text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help="update README.md in place")
    args = ap.parse_args(argv)
    if not args.write:
        for name, text in tables().items():
            print(f"[{name}]\n\n{text}")
        return 0
    text = README.read_text(encoding="utf-8")
    README.write_text(with_tables(text), encoding="utf-8")
    print(f"{README}: {len(BLOCK.findall(text))} option tables written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
