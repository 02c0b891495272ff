"""Scenario files (TOML): robot, start and goal, planner options, simulation settings, faults
and the closed loop's feedback.

Format (every key optional except ``start`` and ``goal``; angles may be written as simple
expressions of ``pi`` such as ``"3*pi/4"``)::

    name = "paper_k2.5"
    description = "Section III-C example"
    start = [0, 0, "3*pi/4", 2, 2]      # (ϑ, ϕ, ψ, x, y)
    goal  = [0, 0, 0, 0, 0]

    [robot]          # k, c, R and friction override the MJCF model's values (variants built in code)
    k = 2.5
    c = 0.05
    R = 1.0
    friction = 1.0           # μ of the shell-floor contact (was [simulation] friction)

    [planner]        # see PlannerOptions
    method = "optimal"       # or "steering" (the paper's strategy alone)
    eta = 0.6
    dT = 1.0
    tol = 1e-3
    max_iterations = 100
    timing = "linear"        # or "quintic"

    [optimal]        # the minimum-time optimiser of method "optimal", see MotionOptions
    time_cap = 1.6
    time_slack = 2.0
    intervals = 16
    starts = 4

    [simulation]     # MuJoCo playback, see SimulationSettings
    closed_loop = false
    planner_k_scale = 1.0    # planner's k = model k × this (to test robustness)
    tolerance = 1e-3
    time_law = "optimal"     # or "uniform"; planning.timing
    friction_margin = 0.5    # fractions of μ, ctrlrange, forcerange the timing may use
    speed_margin = 0.8
    force_margin = 0.8
    run_tolerance = 1e-3     # gates (checks.gate_run): |MuJoCo − plan| at every sample,
    slip_tolerance = 1e-4    # slip speed [m/s], measured friction demand / μ
    friction_gate = 0.9
    force_gate = 0.99        # measured actuator force / forcerange

    [faults]         # faults and disturbances (simulation.faults.Faults); default: none
    [feedback]       # the closed loop (planning.feedback.FeedbackOptions)
"""

from __future__ import annotations

import ast
import json
import math
import operator
import re
import tomllib
import warnings
from importlib import resources
from pathlib import Path
from typing import Any

from ..planning.feedback import FeedbackOptions
from ..planning.motion_options import MotionOptions
from ..planning.params import ParameterError, RobotParams
from ..planning.planner_options import PlannerOptions
from ..planning.schema import from_table, unknown_keys
from ..planning.state import check_state
from ..simulation.faults import Faults
from ..simulation.scenario import Scenario
from ..simulation.settings import MOVED_KEYS, RobotSettings, SimulationSettings, moved_key_message
from .untrusted import UntrustedFileError, read_regular

SCENARIO_DIR = Path(str(resources.files("sphere_rotors.app") / "scenarios"))


class ScenarioError(ValueError):
    """A scenario file is missing, malformed, or has unknown keys or bad values."""


#: A scenario name is a label and the default output folder's name: no paths, no control
#: characters, at most this long.
MAX_NAME = 100
#: Longest expression of pi accepted for a number, and deepest nesting.
MAX_EXPRESSION = 200
MAX_EXPRESSION_DEPTH = 20
_NAME_FORBIDDEN = re.compile(r"[/\\\x00-\x1f\x7f]")


def check_name(name: object) -> str:
    """A scenario name: a non-empty string of at most :data:`MAX_NAME` characters, no path
    separators or control characters, not ``.`` or ``..``."""
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(f"name: expected a non-empty string, got {name!r}")
    if len(name) > MAX_NAME:
        raise ScenarioError(f"name: at most {MAX_NAME} characters, got {len(name)}")
    if _NAME_FORBIDDEN.search(name) or name.strip() in (".", ".."):
        raise ScenarioError(
            f"name: {name!r} must not contain path separators or control characters "
            "(it names the default output folder)"
        )
    return name


def folder_name(name: str) -> str:
    """The default output folder's name for a scenario name: letters, digits, ``._-`` kept,
    anything else replaced by ``_``, never starting with a dot (it stays inside ``out/``)."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", name)[:MAX_NAME].lstrip(".")
    return safe or "scenario"


_OPS: dict[type, Any] = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
        ast.Div: operator.truediv, ast.Pow: operator.pow, ast.USub: operator.neg,
        ast.UAdd: operator.pos}  # fmt: skip


def eval_expression(text: str, where: str) -> float:
    """Evaluate a number or a simple arithmetic expression of ``pi`` (no names, no calls).

    At most :data:`MAX_EXPRESSION` characters and :data:`MAX_EXPRESSION_DEPTH` levels of
    nesting; the result must be a finite real number.
    """
    bad = ScenarioError(f"{where}: {text[:60]!r} is not a number or an expression of pi")
    if len(text) > MAX_EXPRESSION:
        raise ScenarioError(
            f"{where}: expression of {len(text)} characters (at most {MAX_EXPRESSION})"
        )

    def ev(node: ast.AST, depth: int) -> float:
        if depth > MAX_EXPRESSION_DEPTH:
            raise ScenarioError(
                f"{where}: expression nested deeper than {MAX_EXPRESSION_DEPTH} levels"
            )
        if isinstance(node, ast.Expression):
            return ev(node.body, depth + 1)
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, int | float)
            and not isinstance(node.value, bool)
        ):
            return float(node.value)
        if isinstance(node, ast.Name) and node.id == "pi":
            return math.pi
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.left, depth + 1), ev(node.right, depth + 1))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.operand, depth + 1))
        raise bad

    try:
        value = ev(ast.parse(text.strip(), mode="eval"), 0)
    except ScenarioError:
        raise
    except (SyntaxError, ValueError, ZeroDivisionError, OverflowError, RecursionError,
            MemoryError, TypeError):  # fmt: skip
        raise bad from None
    if isinstance(value, complex) or not isinstance(value, float):
        raise ScenarioError(f"{where}: {text[:60]!r} is not a real number")
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: {text[:60]!r} is not finite")
    return value


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool):
        raise ScenarioError(f"{where}: expected a number, got {value!r}")
    if isinstance(value, int | float):
        v = float(value)
    elif isinstance(value, str):
        v = eval_expression(value, where)
    else:
        raise ScenarioError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(v):
        raise ScenarioError(f"{where}: must be finite, got {v}")
    return v


def _state(value: Any, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != 5:
        raise ScenarioError(f"{where}: expected a list of 5 values (ϑ, ϕ, ψ, x, y), got {value!r}")
    s = tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))
    try:
        check_state(where, s)
    except ParameterError as e:
        raise ScenarioError(str(e)) from None
    return s


def _section(cls: type, table: Any, where: str) -> Any:
    """The options of ``[where]`` (their declarations give the keys, kinds and ranges)."""
    if not isinstance(table, dict):
        raise ScenarioError(f"[{where}] must be a table")
    try:
        return from_table(cls, table, number=lambda v, key: _number(v, f"[{where}] {key}"))
    except ParameterError as e:
        raise ScenarioError(f"[{where}] {e}") from None


_TOP = {"name", "description", "start", "goal", "robot", "planner", "optimal", "simulation",
        "faults", "feedback"}  # fmt: skip


def move_deprecated_keys(data: dict, where: str = "") -> dict:
    """``data`` (a scenario or campaign spec as parsed) with every key written in its old
    section (:data:`~sphere_rotors.simulation.settings.MOVED_KEYS`) moved to its new one, each
    with a :class:`FutureWarning` naming the new key (``where``: the file, for the message); the
    same key in both sections is a :class:`ScenarioError`. ``data`` itself is not changed."""
    out = dict(data)
    for (old_s, key), (new_s, new_key) in MOVED_KEYS.items():
        old = out.get(old_s)
        if not isinstance(old, dict) or key not in old:
            continue
        new = out.get(new_s, {})
        if not isinstance(new, dict):
            continue  # reported as "[robot] must be a table" by the section's own check
        if new_key in new:
            raise ScenarioError(f"[{old_s}] {key} and [{new_s}] {new_key} both given: keep "
                                f"[{new_s}] {new_key} only")  # fmt: skip
        out[old_s] = {k: v for k, v in old.items() if k != key}
        out[new_s] = {**new, new_key: old[key]}
        msg = moved_key_message((old_s, key), (new_s, new_key))
        warnings.warn(f"{where}: {msg}" if where else msg, FutureWarning, stacklevel=3)
    return out


def parse_scenario(data: dict, *, name: str = "scenario", path: Path | None = None) -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML); a key in its old section
    (:func:`move_deprecated_keys`) is read in its new one, with a deprecation warning."""
    unknown = unknown_keys(data, sorted(_TOP))
    if unknown:
        raise ScenarioError(unknown)
    data = move_deprecated_keys(data, "" if path is None else path.name)
    for key in ("start", "goal"):
        if key not in data:
            raise ScenarioError(f"missing '{key}' (a list of 5 values ϑ, ϕ, ψ, x, y)")
    robot = _section(RobotSettings, data.get("robot", {}), "robot")
    if robot.k is not None or robot.c is not None or robot.R is not None:
        try:  # validate the ranges early, with the planner's own rules
            RobotParams(
                R=1.0 if robot.R is None else robot.R,
                k=2.5 if robot.k is None else robot.k,
                c=0.1 if robot.c is None else robot.c,
            )
        except ParameterError as e:
            raise ScenarioError(f"[robot]: {e}") from None
    sim = _section(SimulationSettings, data.get("simulation", {}), "simulation")
    nm = check_name(data.get("name", name))
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError(f"description: expected a string, got {desc!r}")
    return Scenario(
        name=nm, description=desc, start=_state(data["start"], "start"),
        goal=_state(data["goal"], "goal"), robot=robot,
        planner=_section(PlannerOptions, data.get("planner", {}), "planner"),
        simulation=sim, path=path, faults=_section(Faults, data.get("faults", {}), "faults"),
        feedback=_section(FeedbackOptions, data.get("feedback", {}), "feedback"),
        optimal=_section(MotionOptions, data.get("optimal", {}), "optimal"),
    )  # fmt: skip


def shipped_scenarios() -> list[Path]:
    """The scenario files shipped with the package, sorted by name."""
    return sorted(SCENARIO_DIR.glob("*.toml"))


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """An existing scenario file, or the shipped scenario of that bare name.

    A name with a folder in it or ending in ``.toml`` is a path and must exist (a mistyped path
    never falls back to a shipped scenario); a bare name such as ``paper_k2.5`` names a
    shipped scenario.
    """
    text = str(name_or_path)
    names = ", ".join(q.stem for q in shipped_scenarios())
    p = Path(text)
    try:
        if p.is_file():
            return p
    except OSError as e:  # a name longer than the file system allows, say
        raise ScenarioError(f"no scenario file {text[:60]!r}... ({e.strerror})") from None
    if not text or "/" in text or "\\" in text or text.endswith(".toml") or text in (".", ".."):
        raise ScenarioError(f"no scenario file {text!r} (shipped scenarios, by name: {names})")
    cand = SCENARIO_DIR / f"{text}.toml"
    try:
        if cand.is_file():
            return cand
    except OSError as e:
        raise ScenarioError(f"no scenario file {text[:60]!r}... ({e.strerror})") from None
    raise ScenarioError(f"no scenario file or shipped scenario {text!r} (shipped: {names})")


#: The largest scenario or campaign spec file read [bytes] (the shipped ones are under 4 kB).
TOML_MAX_BYTES = 2**20


def read_toml_text(path: Path) -> str:
    """The text of a TOML file: a regular file (no FIFO or device) of at most
    :data:`TOML_MAX_BYTES`, else a :class:`ScenarioError` naming it; a UTF-8 byte-order mark
    (which TOML does not allow, and ``tomllib`` reports as "Invalid statement (line 1,
    column 1)") is named."""
    try:
        raw = read_regular(path, limit=TOML_MAX_BYTES)
    except UntrustedFileError as e:
        raise ScenarioError(str(e)) from None
    text = raw.decode("utf-8")
    if text.startswith("\ufeff"):
        raise ScenarioError(
            f"{path}: starts with a UTF-8 byte-order mark (BOM), which TOML does not allow; "
            "save the file as UTF-8 without BOM"
        )
    return text


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario file, or a shipped scenario by name."""
    path = resolve_scenario_path(name_or_path)
    try:
        data = tomllib.loads(read_toml_text(path))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: malformed TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: malformed TOML: nested too deeply") from None
    except (OSError, UnicodeDecodeError, MemoryError) as e:
        raise ScenarioError(f"{path}: cannot read: {e}") from None
    try:
        return parse_scenario(data, name=path.stem, path=path)
    except ScenarioError as e:
        raise ScenarioError(f"{path.name}: {e}") from None


# ----------------------------------------------------------------------------------------------
# Writing (a small TOML writer: tables of numbers, strings, booleans and lists)

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ScenarioError(f"{where}: TOML has no {v}")
        return repr(v)  # shortest text that reads back as the same double
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x, where) for x in v) + "]"
    raise ScenarioError(f"{where}: cannot write {type(v).__name__} {v!r} to TOML")


def _toml_key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else json.dumps(k, ensure_ascii=False)


def toml_text(data: dict) -> str:
    """TOML of a dict of values and one level of tables (None values are left out: TOML has no
    null, and every scenario key that may be None defaults to None)."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif v is not None:
            lines.append(f"{_toml_key(k)} = {_toml_value(v, k)}")
    for k, table in tables:
        lines += ["", f"[{_toml_key(k)}]"]
        for kk, vv in table.items():
            if isinstance(vv, dict):
                raise ScenarioError(f"{k}.{kk}: nested tables are not written")
            if vv is not None:
                lines.append(f"{_toml_key(kk)} = {_toml_value(vv, f'{k}.{kk}')}")
    return "\n".join(lines) + "\n"
