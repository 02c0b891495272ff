"""The README and the documentation pages say what the code does: the option tables are the ones
the options' declarations give, the commands parse with the real parser, the example files load,
the Python snippets run; and the README stays a front page (short, no commit hashes, its links
and make targets real)."""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
SCRIPT = ROOT / "scripts" / "option_tables.py"

#: A fenced code block: its language and its text.
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
#: A 7-40 digit hexadecimal word: what a commit hash looks like.
HEX_WORD = re.compile(r"\b[0-9a-f]{7,40}\b")
#: A Markdown link or image target.
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _option_tables():
    spec = importlib.util.spec_from_file_location("option_tables", SCRIPT)
    assert spec is not None and spec.loader is not None
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    return tables


def _pages() -> list[Path]:
    """README.md and every hand-written page of the site."""
    return [README, *sorted(DOCS.rglob("*.md"))]


def _blocks(path: Path, language: str) -> list[str]:
    return [m.group(2) for m in FENCE.finditer(path.read_text(encoding="utf-8"))
            if m.group(1) == language]  # fmt: skip


def _block_with(path: Path, language: str, needle: str) -> str:
    found = [b for b in _blocks(path, language) if needle in b]
    assert len(found) == 1, f"{path.name}: expected one {language} block with {needle!r}"
    return found[0]


def test_option_tables_are_generated_from_the_declarations():
    tables = _option_tables()
    assert tables.pages() == _pages()
    sections: list[str] = []
    for page in _pages():
        text = page.read_text(encoding="utf-8")
        sections += [m.group(2) for m in tables.BLOCK.finditer(text)]
        assert tables.with_tables(text) == text, f"{page}: run scripts/option_tables.py --write"
    # Every section's table stands once in the pages: robot, planner, optimal, simulation, faults,
    # feedback.
    assert sorted(sections) == sorted(tables.SECTIONS) and len(sections) == 6


def test_readme_is_a_front_page():
    data = README.read_bytes()
    assert len(data) <= 15_000, f"README.md is {len(data)} bytes; move detail into docs/"
    hashes = HEX_WORD.findall(data.decode("utf-8"))
    assert not hashes, f"README.md cites commit hashes (or hash-like words): {hashes}"


def test_hash_check_can_fail():
    assert HEX_WORD.findall("at 47c1eee and fd7c12a, 20141002") == [
        "47c1eee",
        "fd7c12a",
        "20141002",
    ]
    assert not HEX_WORD.findall("631 tests in 343 s, 0.975 (0.943 - 0.989), 1e-12")


def test_readme_links_resolve_and_its_pages_are_in_the_site():
    text = README.read_text(encoding="utf-8")
    targets = [t.split("#")[0] for t in LINK.findall(text)
               if not t.startswith(("http://", "https://", "#"))]  # fmt: skip
    assert len(targets) >= 10, targets  # the README points into the docs for every task
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, f"README.md links to missing files: {missing}"
    nav = (DOCS / "SUMMARY.md").read_text(encoding="utf-8")
    for t in targets:
        if t.startswith("docs/") and t.endswith(".md"):
            assert f"({Path(t).relative_to('docs').as_posix()})" in nav, f"{t} is not in the nav"


def test_every_page_is_in_the_nav():
    nav = (DOCS / "SUMMARY.md").read_text(encoding="utf-8")
    linked = set(LINK.findall(nav))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")} - {"SUMMARY.md"}
    assert not pages - linked, f"pages missing from docs/SUMMARY.md: {sorted(pages - linked)}"


def test_make_targets_named_exist():
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    targets = set(re.findall(r"^([\w-]+):", makefile, re.M))
    for page in _pages():
        named = set(re.findall(r"`make ([\w-]+)", page.read_text(encoding="utf-8")))
        named |= {w for b in _blocks(page, "sh") for w in re.findall(r"^make ([\w-]+)", b, re.M)}
        assert named <= targets, (
            f"{page.name} names make targets that do not exist: {named - targets}"
        )


def _commands() -> list[tuple[str, list[str]]]:
    """Every ``sphere-rotors`` command of a shell block in the README and the pages."""
    found = []
    for page in _pages():
        for block in _blocks(page, "sh"):
            for line in block.splitlines():
                words = shlex.split(line, comments=True)
                at = [i for i, w in enumerate(words) if w.endswith("sphere-rotors")]
                if at:
                    found.append((f"{page.relative_to(ROOT)}: {line.strip()}", words[at[0] + 1 :]))
    return found


def test_the_documented_commands_parse():
    from sphere_rotors.cli import build_parser, command_of, join_negative_values

    commands = _commands()
    readme = [c for c in commands if c[0].startswith("README.md")]
    assert len(readme) >= 8 and len(commands) >= 25, len(commands)
    for where, argv in commands:
        words = join_negative_values(argv)
        try:
            build_parser(command_of(words)).parse_args(words)
        except SystemExit as e:
            pytest.fail(f"{where}: does not parse (exit {e.code})")


def test_a_wrong_command_would_be_caught():
    from sphere_rotors.cli import build_parser, command_of

    with pytest.raises(SystemExit):
        words = ["play", "general", "--closed-loop"]  # no such flag: the test above must fail
        build_parser(command_of(words)).parse_args(words)


def test_the_example_scenario_file_is_a_valid_scenario():
    from sphere_rotors.app.scenario_files import parse_scenario

    text = _block_with(DOCS / "guide" / "scenarios.md", "toml", 'name = "paper_k2.5"')
    scenario = parse_scenario(tomllib.loads(text))
    assert scenario.planner.method == "optimal" and scenario.planner.eta_law == "auto"
    assert scenario.simulation.law == "optimal" and scenario.robot.k == 2.5


def test_the_faults_example_is_a_valid_scenario():
    from sphere_rotors.app.scenario_files import parse_scenario

    text = _block_with(DOCS / "guide" / "closed-loop.md", "toml", "[faults]")
    data = tomllib.loads(text) | {"start": [0, 0, 0, 1, 0], "goal": [0, 0, 0, 0, 0]}
    scenario = parse_scenario(data)
    assert scenario.simulation.closed_loop and scenario.faults.push_impulse == 1.0


def test_the_example_campaign_spec_is_valid():
    pytest.importorskip("dask")
    from sphere_rotors.batch.spec import parse_spec

    text = _block_with(DOCS / "guide" / "campaigns.md", "toml", 'name = "my_study"')
    spec = parse_spec(tomllib.loads(text))
    assert spec.cases == 48 and spec.seed == 20141002


def _python_blocks() -> list[tuple[str, str]]:
    pages = [README, DOCS / "index.md", DOCS / "guide" / "python-api.md"]
    return [(p.name, b) for p in pages for b in _blocks(p, "python")]


@pytest.mark.slow
@pytest.mark.parametrize("where,code", _python_blocks(), ids=lambda v: v[:40])
def test_the_python_snippets_run(where, code, tmp_path):
    env = os.environ | {"PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, f"{where}:\n{code}\n{done.stderr[-3000:]}"
    assert done.stdout.strip(), f"{where}: the snippet printed nothing"
