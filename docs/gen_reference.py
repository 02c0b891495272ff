"""Pages generated at build time (mkdocs-gen-files): the API reference from the docstrings, the
command-line reference from the argparse parsers, the option reference from the options'
declarations, and the example notebooks. Nothing here is copied by hand."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mkdocs_gen_files

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sphere_rotors"
sys.path.insert(0, str(ROOT / "scripts"))

#: Modules left out of the API reference: the ``python -m`` entry point.
SKIP = {"sphere_rotors.__main__"}


def api_reference() -> None:
    """One page per module, ``reference/<dotted path>.md``, and the section's navigation."""
    nav = mkdocs_gen_files.Nav()
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(parts)
        if name in SKIP or any(p.startswith("_") and p != "__init__" for p in parts):
            continue
        inner = parts[1:]  # the path below the package
        is_package = path.name == "__init__.py"
        page = (
            Path("reference", *inner, "index.md")
            if is_package
            else Path("reference", *inner).with_suffix(".md")
        )
        nav[tuple(parts[1:]) or ("sphere_rotors",)] = page.relative_to("reference").as_posix()
        with mkdocs_gen_files.open(page, "w") as fh:
            fh.write(f"::: {name}\n")
        mkdocs_gen_files.set_edit_path(page, path.relative_to(ROOT))
    with mkdocs_gen_files.open("reference/SUMMARY.md", "w") as fh:
        fh.writelines(nav.build_literate_nav())


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse has no public way to list its subparsers
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _arguments_table(parser: argparse.ArgumentParser) -> list[str]:
    """The parser's arguments, group by group: flag, value, default, help."""
    lines: list[str] = []
    for group in parser._action_groups:
        actions = [a for a in group._group_actions if not isinstance(a, argparse._HelpAction)]
        if not actions:
            continue
        title = group.title or "arguments"
        lines += [f"**{title}**", "", "| argument | value | default | description |",
                  "| --- | --- | --- | --- |"]  # fmt: skip
        for a in actions:
            flags = ", ".join(f"`{f}`" for f in a.option_strings) or f"`{a.dest}`"
            takes = a.nargs != 0 and not isinstance(a, argparse._VersionAction)
            value = f"`{a.metavar or a.dest.upper()}`" if takes and a.option_strings else ""
            if a.choices and not isinstance(a, argparse._SubParsersAction):
                value = " \\| ".join(f"`{c}`" for c in a.choices)
            default = "" if a.default in (None, False, argparse.SUPPRESS) else f"`{a.default}`"
            lines.append(f"| {flags} | {value} | {default} | {_cell(a.help or '')} |")
        lines.append("")
    return lines


def cli_reference() -> None:
    """``cli.md``: every subcommand's usage and arguments, from ``sphere_rotors.cli.build_parser``."""
    from sphere_rotors.cli import build_parser

    parser = build_parser()
    out = ["# Command line", "",
           "Generated from the argparse parsers (`sphere_rotors.cli.build_parser`) when the site "
           "is built. Bad input prints `error: ...` and exits with code 2; `validate` "
           "exits 1 when a scenario fails; Ctrl-C (or SIGTERM) exits with 130.", "",
           "```text", parser.format_help().rstrip(), "```", ""]  # fmt: skip
    for name, sub in _subcommands(parser).items():
        out += [f"## `sphere-rotors {name}`", "", sub.description or "", "",
                "```text", sub.format_usage().strip(), "```", ""]  # fmt: skip
        out += _arguments_table(sub)
    with mkdocs_gen_files.open("cli.md", "w") as fh:
        fh.write("\n".join(out))


def option_reference() -> None:
    """``options.md``: the scenario file's option tables, as ``scripts/option_tables.py`` makes
    them for the guides (``docs/guide/scenarios.md``, ``docs/guide/closed-loop.md``)."""
    import option_tables

    out = ["# Options", "",
           "Every option of a scenario file (TOML), its type, default, range and unit, generated "
           "from the options' declarations (`sphere_rotors.planning.schema.option`) when the site "
           "is built. The same declaration gives the command-line flag (`--name` with `-` for "
           "`_`), the JSON echo in `report.json` and the campaign column.", ""]  # fmt: skip
    for section, table in option_tables.tables().items():
        out += [f"## `[{section}]`", "", table]
    with mkdocs_gen_files.open("options.md", "w") as fh:
        fh.write("\n".join(out))


def notebooks() -> None:
    """The example notebooks, executed by mkdocs-jupyter when the site is built."""
    for nb in sorted((ROOT / "examples").glob("*.ipynb")):
        with mkdocs_gen_files.open(f"examples/{nb.name}", "wb") as fh:
            fh.write(nb.read_bytes())
        mkdocs_gen_files.set_edit_path(f"examples/{nb.name}", nb.relative_to(ROOT))


api_reference()
cli_reference()
option_reference()
notebooks()
