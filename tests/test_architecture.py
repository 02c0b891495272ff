"""The package's shape: layers that import only downwards, an acyclic import graph (also through
importlib), a planning core free of MuJoCo, viewers, clusters and files, no process-wide side
effects on import, and a version."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import sphere_rotors
from sphere_rotors.cli import main

PACKAGE = Path(sphere_rotors.__file__).resolve().parent

#: The layers, bottom to top, and what each may import. ``base`` is the leaf every layer may
#: read (the version); ``top`` is the package's face and the command line.
ALLOWED = {
    "base": {"base"},
    "planning": {"base", "planning"},
    # The state estimator (sensors to estimate): the planning core's model, no MuJoCo.
    "estimation": {"base", "planning", "estimation"},
    # The controller (what would run on the robot) uses the planning core, the estimator and
    # nothing above them.
    "control": {"base", "planning", "estimation", "control"},
    "simulation": {"base", "planning", "estimation", "control", "simulation"},
    # The file foundation (scenario files, output folders, JSON, tables) below the front ends.
    "io": {"base", "planning", "estimation", "control", "simulation", "io"},
    "app": {"base", "planning", "estimation", "control", "simulation", "io", "app"},
    # The batch layer stands on the file foundation (io) for its files and progress; it sits
    # above the front ends only for the campaign's Rerun recording of contact paths, which is
    # drawn with the recording's own helpers (app.recording, imported when it is made).
    "batch": {"base", "planning", "estimation", "control", "simulation", "io", "app", "batch"},
    "top": {"base", "planning", "estimation", "control", "simulation", "io", "app", "batch", "top"},
    # The reproduction study stands outside the library: it may use it, nothing imports it (it
    # samples the plans as the path figures do, app.paths_figure.sample_pieces).
    "reproduction": {
        "base",
        "planning",
        "estimation",
        "control",
        "simulation",
        "io",
        "app",
        "batch",
        "reproduction",
    },
}
#: Top-level modules that are not a layer of their own.
BASE_MODULES = {"version", "extras", "interrupts", "compiled"}
#: What the paper's mathematics may not touch: MuJoCo, the viewer and video, the cluster, the
#: result store, and files.
PLANNING_FORBIDDEN_IMPORTS = {"mujoco", "rerun", "mediapy", "dask", "distributed", "pyarrow",
                              "matplotlib", "tomllib", "pathlib", "shutil", "tempfile", "glob"}  # fmt: skip
FILE_CALLS = {"open", "write_text", "write_bytes", "read_text", "read_bytes", "mkdir", "unlink",
              "rmdir", "savefig", "savez", "savez_compressed"}  # fmt: skip


def _modules() -> dict[str, Path]:
    """Dotted module names under the package (``planning.steering.laws``; a package's
    ``__init__`` is the package itself; the package's own face is ``""``)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str, path: Path, node: ast.ImportFrom) -> list[str]:
    """The package modules an ``ImportFrom`` names (its module, and its names when they are
    modules themselves)."""
    is_package = path.name == "__init__.py"
    here = name.split(".") if name else []
    base = here if is_package else here[:-1]
    if node.level:
        base = base[: len(base) - (node.level - 1)]
        target = ".".join([*base, *(node.module.split(".") if node.module else [])])
    elif node.module == "sphere_rotors" or (node.module or "").startswith("sphere_rotors."):
        target = node.module[len("sphere_rotors.") :] if "." in node.module else ""
    else:
        return []
    found = [target] if target in MODULES else []
    for alias in node.names:
        sub = f"{target}.{alias.name}" if target else alias.name
        if sub in MODULES:
            found.append(sub)
    return found


def _imports(name: str, path: Path) -> tuple[set[str], set[str]]:
    """(package modules, other top-level packages) that ``name`` imports anywhere."""
    inside, outside = set(), set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            targets = _resolve(name, path, node)
            if targets:
                inside.update(targets)
            elif not node.level and node.module:
                outside.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("sphere_rotors."):
                    inside.add(a.name[len("sphere_rotors.") :])
                else:
                    outside.add(a.name.split(".")[0])
    inside.discard(name)
    return inside, outside


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def layer(module: str) -> str:
    """The layer of a package module (see :data:`ALLOWED`)."""
    head = module.split(".")[0]
    if head in ALLOWED and head not in ("base", "top"):
        return head
    return "base" if head in BASE_MODULES else "top"


def layer_violations(graph: dict[str, tuple[set[str], set[str]]]) -> list[str]:
    """Every import of a module from a layer its own may not import."""
    bad = []
    for m, (inside, _) in sorted(graph.items()):
        for d in sorted(inside):
            if layer(d) not in ALLOWED[layer(m)]:
                bad.append(f"{m} ({layer(m)}) imports {d} ({layer(d)})")
    return bad


def test_layers_import_only_downwards():
    assert not layer_violations(GRAPH), "\n".join(layer_violations(GRAPH))


def test_the_layer_rule_catches_an_upward_import():
    """The check itself: an injected import of the file foundation by the planning core is found."""
    graph = {m: (set(i), set(o)) for m, (i, o) in GRAPH.items()}
    graph["planning.plan"][0].add("io.jsonio")
    assert layer_violations(graph) == ["planning.plan (planning) imports io.jsonio (io)"]


def test_the_layer_rule_keeps_the_controller_off_the_simulation():
    """The controller must run on a robot: an import of the simulation (MuJoCo) is found."""
    graph = {m: (set(i), set(o)) for m, (i, o) in GRAPH.items()}
    graph["control.controller"][0].add("simulation.plant")
    assert layer_violations(graph) == [
        "control.controller (control) imports simulation.plant (simulation)"
    ]


#: What the batch layer and the reproduction read of the front ends (``app``), and nothing more:
#: their files and progress come from the file foundation (``io``).
FRONT_ENDS_USED = {"batch": {"app.recording"}, "reproduction": {"app.paths_figure"}}


def test_batch_and_reproduction_read_of_the_front_ends_only_what_is_named():
    used = {top: sorted(d for m, (inside, _) in GRAPH.items() if layer(m) == top
                        for d in inside if layer(d) == "app")
            for top in FRONT_ENDS_USED}  # fmt: skip
    assert {top: set(ds) for top, ds in used.items()} == FRONT_ENDS_USED, used


def test_there_are_at_least_three_subpackages_and_every_module_is_in_one():
    subpackages = {m.split(".")[0] for m in MODULES if "." in m}
    assert {"planning", "simulation", "io", "app", "batch"} <= subpackages
    loose = {m for m in MODULES if "." not in m} - {"", "cli", "__main__", *BASE_MODULES,
                                                      *subpackages}  # fmt: skip
    assert not loose, f"modules outside the layers: {sorted(loose)}"


def test_the_planning_core_touches_no_mujoco_viewer_cluster_or_file():
    """Nor does the controller layer (it is to run on the robot's computer)."""
    for m, (_, outside) in GRAPH.items():
        if layer(m) not in ("planning", "estimation", "control"):
            continue
        assert not outside & PLANNING_FORBIDDEN_IMPORTS, (m, outside & PLANNING_FORBIDDEN_IMPORTS)
        for node in ast.walk(ast.parse(MODULES[m].read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call):
                f = node.func
                called = f.id if isinstance(f, ast.Name) else getattr(f, "attr", None)
                assert called not in FILE_CALLS, f"{m}: {called}() at line {node.lineno}"


def test_import_graph_has_no_cycles():
    graph = {m: inside for m, (inside, _) in GRAPH.items()}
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
    for p in PACKAGE.rglob("*.py"):
        text = p.read_text(encoding="utf-8")
        assert "import_module" not in text and "__import__(" not in text, p.name


def test_reading_a_scenario_leaves_mujoco_unimported():
    """MuJoCo reads MUJOCO_GL when it is first imported: the command line chooses it after
    importing the package and reading the scenario, so neither may import MuJoCo."""
    code = (
        "import sys, sphere_rotors, sphere_rotors.cli; "
        "sphere_rotors.load_scenario('paper_k2.5'); print('mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip() == "False"


def test_reading_a_scenario_leaves_the_optimiser_unimported():
    """The options of the optimiser and of the real-time loop's solvers live apart from it
    (``planning/motion_options.py``): reading a scenario or starting the command line does not
    import ``planning.optimal`` (0.50 -> 0.42 s to import the scenario module, medians of 8)."""
    code = (
        "import sys, sphere_rotors, sphere_rotors.cli; "
        "sphere_rotors.load_scenario('paper_k2.5'); "
        "print(any(m.startswith('sphere_rotors.planning.optimal') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip() == "False"


@pytest.mark.slow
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
