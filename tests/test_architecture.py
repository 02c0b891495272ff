"""The package's shape: an acyclic import graph (also through importlib), no process-wide side
effects on import, and a version."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import sphere_rotors
from sphere_rotors.cli import main

PACKAGE = Path(sphere_rotors.__file__).resolve().parent


def _internal_imports(path: Path) -> set[str]:
    """Modules of the package that ``path`` imports anywhere (top level or inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                base = node.module or ""
                if base:
                    found.add(base.split(".")[0])
                else:  # from . import a, b
                    found.update(a.name for a in node.names)
            elif node.module and node.module.startswith("sphere_rotors."):
                found.add(node.module.split(".")[1])
            elif node.module == "sphere_rotors":
                found.update(a.name for a in node.names)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("sphere_rotors."):
                    found.add(a.name.split(".")[1])
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    return {m for m in found if m in modules and m != path.stem}


def test_import_graph_has_no_cycles():
    graph = {p.stem: _internal_imports(p) for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    for deps in graph.values():
        deps.discard("__init__")
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycle = [*stack[stack.index(d) :], d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_no_module_imports_through_importlib():
    for p in PACKAGE.glob("*.py"):
        text = p.read_text(encoding="utf-8")
        assert "import_module" not in text and "__import__(" not in text, p.name


def test_importing_the_package_leaves_the_environment_alone():
    code = (
        "import os, json; before = dict(os.environ); "
        "import sphere_rotors, sphere_rotors.app.play, sphere_rotors.app.video, sphere_rotors.cli; "
        "print(json.dumps(dict(os.environ) == before))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip() == "true"


def test_version(capsys):
    try:
        main(["--version"])
    except SystemExit as e:
        assert e.code == 0
    assert capsys.readouterr().out.strip() == f"sphere-rotors {sphere_rotors.__version__}"
