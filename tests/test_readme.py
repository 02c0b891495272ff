"""The README's option tables are the ones the options' declarations give."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "option_tables.py"


def test_readme_option_tables_are_generated_from_the_declarations():
    spec = importlib.util.spec_from_file_location("option_tables", SCRIPT)
    assert spec is not None and spec.loader is not None
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    text = tables.README.read_text(encoding="utf-8")
    # One table per scenario section (robot, planner, optimal, simulation, faults, feedback).
    assert sorted(m[1] for m in tables.BLOCK.findall(text)) == sorted(tables.SECTIONS)
    assert tables.with_tables(text) == text, "run scripts/option_tables.py --write"
