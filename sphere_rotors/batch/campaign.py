"""Monte Carlo campaigns: a population of scenarios drawn from a spec, run on Dask, streamed to
Parquet, resumable.

``sphere-rotors campaign SPEC.toml --out DIR [--scheduler ADDRESS | --workers N]``. A spec (TOML)
gives distributions over the start and goal states (ϑ, ϕ, ψ, x, y), the robot (k, c, R), the
planner options and the simulation settings, a seed and a number of cases. Case ``i`` is drawn from
its own generator, ``default_rng(SeedSequence(seed, spawn_key=(i,)))`` (the ``i``-th child of
``SeedSequence(seed).spawn``), so the same seed gives the same cases whatever the number of
workers and the order in which they finish. Each case is a complete scenario file (``cases/``)
that ``sphere-rotors play`` replays on its own.

Every case runs :func:`sphere_rotors.pipeline.run_pipeline` (plan, MuJoCo playback, checks,
closed loop) on a Dask worker and becomes one flat row (:data:`SCHEMA`); a case that raises is a
row with status ``error`` and its cause. Finished rows are written in batches as Parquet part
files (``results/part-XXXXX.parquet``, each moved into place atomically); a re-run of the same
command reads them, skips the cases already done and computes only the missing ones. At the end
the parts are consolidated into ``results.parquet`` (sorted by case id).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import logging
import math
import os
import re
import socket
import sys
import time
import tomllib
import traceback
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..app.arguments import UsageError
from ..app.atomic import atomic_path, write_atomic
from ..app.jsonio import json_text
from ..app.scenario_files import (
    RobotSettings,
    ScenarioError,
    SimulationSettings,
    eval_expression,
    parse_scenario,
)
from ..planning.planner_options import PlannerOptions
from ..planning.schema import options_of
from ..planning.state import STATE_NAMES, wrapped_difference

# ----------------------------------------------------------------------------------------------
# The spec


class CampaignError(ValueError):
    """A campaign spec or output folder cannot be used (the message names the field or path)."""


#: Distribution kinds of a spec entry written as a one-key table (``{uniform = [lo, hi]}``).
DISTRIBUTIONS = ("uniform", "loguniform", "choice", "grid")
#: Keys of ``[goal]`` besides the state: the goal's position relative to the start, in polar form.
GOAL_POLAR = ("distance", "bearing")
_TOP = {"name", "description", "seed", "cases", "start", "goal", "robot", "planner", "simulation"}
#: Spec format version (in campaign.json).
SPEC_VERSION = 1


#: The option sections of a scenario (and of a spec), with their options classes.
SECTIONS: dict[str, type] = {"robot": RobotSettings, "planner": PlannerOptions,
                             "simulation": SimulationSettings}  # fmt: skip
#: Prefixes of their columns in a row.
COLUMN_PREFIXES = {"robot": "robot", "planner": "planner", "simulation": "sim"}


def _section_kinds() -> dict[str, dict[str, str]]:
    """The keys a spec section accepts and their value kinds (the scenario's own sections)."""
    state = dict.fromkeys(STATE_NAMES, "float")
    out = {"start": state, "goal": {**state, **dict.fromkeys(GOAL_POLAR, "float")}}
    for name, cls in SECTIONS.items():
        out[name] = {o.name: o.kind for o in options_of(cls)}
    return out


SECTION_KINDS = _section_kinds()


@dataclass(frozen=True)
class Distribution:
    """One spec entry: a constant, or a distribution to draw from.

    Attributes
    ----------
    kind : str
        ``constant``, ``uniform`` (on [lo, hi]), ``loguniform`` (log-uniform on [lo, hi], lo > 0),
        ``choice`` (uniformly one of ``values``) or ``grid`` (every value, crossed with the other
        grids; case ``i`` takes grid point ``i mod size``).
    values : tuple
        The constant, the bounds, or the list.
    """

    kind: str
    values: tuple

    def draw(self, rng: np.random.Generator) -> Any:
        """A value for one case (grids are resolved by :meth:`CampaignSpec.case`)."""
        if self.kind == "constant":
            return self.values[0]
        if self.kind == "uniform":
            return float(rng.uniform(self.values[0], self.values[1]))
        if self.kind == "loguniform":
            lo, hi = math.log(self.values[0]), math.log(self.values[1])
            return float(math.exp(rng.uniform(lo, hi)))
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        raise AssertionError(f"grid entries are not drawn: {self}")


def _value(v: Any, kind: str, where: str) -> Any:
    if kind == "float":
        if isinstance(v, bool) or not isinstance(v, int | float | str):
            raise CampaignError(f"{where}: expected a number, got {v!r}")
        x = eval_expression(v, where) if isinstance(v, str) else float(v)
        if not math.isfinite(x):
            raise CampaignError(f"{where}: must be finite, got {x}")
        return x
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise CampaignError(f"{where}: expected an integer, got {v!r}")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise CampaignError(f"{where}: expected true or false, got {v!r}")
        return v
    if not isinstance(v, str):
        raise CampaignError(f"{where}: expected a string, got {v!r}")
    return v


def parse_distribution(v: Any, kind: str, where: str) -> Distribution:
    """A spec entry: a plain value (constant) or ``{uniform | loguniform | choice | grid = ...}``."""
    if not isinstance(v, dict):
        try:
            return Distribution("constant", (_value(v, kind, where),))
        except ScenarioError as e:
            raise CampaignError(str(e)) from None
    if len(v) != 1 or next(iter(v)) not in DISTRIBUTIONS:
        raise CampaignError(
            f"{where}: a distribution is a table with one key of {', '.join(DISTRIBUTIONS)}, "
            f"got {v!r}"
        )
    dist, arg = next(iter(v.items()))
    if not isinstance(arg, list) or not arg:
        raise CampaignError(f"{where}: {dist} needs a non-empty list, got {arg!r}")
    try:
        vals = tuple(_value(a, kind, f"{where}.{dist}[{j}]") for j, a in enumerate(arg))
    except ScenarioError as e:
        raise CampaignError(str(e)) from None
    if dist in ("uniform", "loguniform"):
        if kind != "float":
            raise CampaignError(f"{where}: {dist} needs a real-valued key; use choice or grid")
        if len(vals) != 2 or vals[0] > vals[1]:
            raise CampaignError(f"{where}: {dist} = [lo, hi] with lo <= hi, got {arg!r}")
        if dist == "loguniform" and vals[0] <= 0:
            raise CampaignError(f"{where}: loguniform bounds must be positive, got {arg!r}")
    return Distribution(dist, vals)


def spec_hash(data: dict) -> str:
    """SHA-256 of the spec's canonical JSON without ``cases`` (raising ``cases`` extends a
    campaign: case ``i`` depends on the seed and ``i`` only)."""
    body = {k: v for k, v in data.items() if k != "cases"}
    try:
        text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise CampaignError(
            f"spec holds a value that is not a number, string or list: {e}"
        ) from None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def case_rng(seed: int, case_id: int) -> np.random.Generator:
    """The generator of case ``case_id``: ``SeedSequence(seed).spawn(n)[case_id]`` for any n."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(case_id,)))


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign spec.

    Attributes
    ----------
    name, description : str
    seed : int
        Root of every case's generator (:func:`case_rng`).
    cases : int
        Number of cases (ids 0 .. cases − 1).
    entries : tuple of (section, key, Distribution)
        In the canonical draw order: start and goal in state order (then ``distance``,
        ``bearing``), robot, planner and simulation keys sorted by name. The draws of a case do
        not depend on the order of the keys in the file.
    data : dict
        The spec as read (its hash is :attr:`hash`).
    """

    name: str
    description: str
    seed: int
    cases: int
    entries: tuple[tuple[str, str, Distribution], ...]
    data: dict = field(repr=False)
    path: Path | None = None

    @property
    def hash(self) -> str:
        return spec_hash(self.data)

    @property
    def grid(self) -> list[tuple[str, str, tuple]]:
        return [(s, k, d.values) for s, k, d in self.entries if d.kind == "grid"]

    @property
    def grid_size(self) -> int:
        return math.prod(len(v) for _, _, v in self.grid)

    def case_name(self, case_id: int) -> str:
        return f"{self.name}_{case_id:05d}"

    def case(self, case_id: int) -> dict:
        """The scenario dict of case ``case_id`` (the TOML of :func:`toml_text`; parse it with
        :func:`sphere_rotors.scenario.parse_scenario`)."""
        if not 0 <= case_id < self.cases:
            raise CampaignError(f"case id {case_id} outside 0..{self.cases - 1}")
        rng = case_rng(self.seed, case_id)
        grid = self.grid
        point: dict[tuple[str, str], Any] = {}
        if grid:  # mixed radix, the last grid entry varying fastest
            j = case_id % self.grid_size
            for s, k, vals in reversed(grid):
                j, r = divmod(j, len(vals))
                point[(s, k)] = vals[r]
        values: dict[str, dict[str, Any]] = {s: {} for s in SECTION_KINDS}
        for s, k, d in self.entries:
            values[s][k] = point[(s, k)] if d.kind == "grid" else d.draw(rng)
        start = [values["start"].get(n, 0.0) for n in STATE_NAMES]
        g = values["goal"]
        goal = [g.get(n, 0.0) for n in STATE_NAMES]
        if "distance" in g or "bearing" in g:
            d, b = g.get("distance", 0.0), g.get("bearing", 0.0)
            goal[3], goal[4] = start[3] + d * math.cos(b), start[4] + d * math.sin(b)
        out: dict[str, Any] = {
            "name": self.case_name(case_id),
            "description": f"case {case_id} of campaign {self.name} (seed {self.seed}, spec "
            f"{self.hash[:12]})",
            "start": start,
            "goal": goal,
        }
        for s in ("robot", "planner", "simulation"):
            if values[s]:
                out[s] = dict(values[s])
        return out


def parse_spec(data: dict, *, name: str = "campaign", path: Path | None = None) -> CampaignSpec:
    """Validate a campaign spec given as a dict (the parsed TOML)."""
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise CampaignError(
            f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_TOP))}"
        )
    nm = data.get("name", name)
    if not isinstance(nm, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", nm):
        raise CampaignError(f"name: letters, digits, '_', '-', '.' only, got {nm!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise CampaignError(f"description: expected a string, got {desc!r}")
    seed = data.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignError(f"seed: a non-negative integer is required, got {seed!r}")
    entries: list[tuple[str, str, Distribution]] = []
    for section, kinds in SECTION_KINDS.items():
        table = data.get(section, {})
        if not isinstance(table, dict):
            raise CampaignError(f"[{section}] must be a table")
        bad = sorted(set(table) - set(kinds))
        if bad:
            raise CampaignError(
                f"[{section}]: unknown key(s) {', '.join(bad)}; allowed: {', '.join(kinds)}"
            )
        if section == "goal" and set(GOAL_POLAR) & set(table) and {"x", "y"} & set(table):
            raise CampaignError("[goal]: give x, y or distance, bearing (relative to the start)")
        order = list(kinds) if section in ("start", "goal") else sorted(table)
        for key in order:
            if key in table:
                where = f"[{section}] {key}"
                entries.append((section, key, parse_distribution(table[key], kinds[key], where)))
    grid = math.prod(len(d.values) for _, _, d in entries if d.kind == "grid")
    has_grid = any(d.kind == "grid" for _, _, d in entries)
    cases = data.get("cases", grid if has_grid else None)
    if isinstance(cases, bool) or not isinstance(cases, int) or cases < 1:
        raise CampaignError(f"cases: a positive integer is required, got {cases!r}")
    spec = CampaignSpec(name=nm, description=desc, seed=seed, cases=cases,
                        entries=tuple(entries), data=data, path=path)  # fmt: skip
    spec_hash(data)  # every value must be JSON-representable
    try:  # the fixed parts must make a valid scenario; drawn values are checked per case
        parse_scenario(spec.case(0))
    except ScenarioError as e:
        if not any(d.kind != "constant" for _, _, d in entries):
            raise CampaignError(f"case 0 is not a valid scenario: {e}") from None
    return spec


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file, or a shipped one by name."""
    p = Path(path)
    if not p.is_file():
        shipped = CAMPAIGN_DIR / (p.name if p.suffix == ".toml" else f"{p.name}.toml")
        if not shipped.is_file():
            names = ", ".join(q.stem for q in sorted(CAMPAIGN_DIR.glob("*.toml")))
            raise CampaignError(f"no campaign spec {str(path)!r} (shipped: {names})")
        p = shipped
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{p}: malformed TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CampaignError(f"{p}: cannot read: {e}") from None
    try:
        return parse_spec(data, name=p.stem, path=p)
    except CampaignError as e:
        raise CampaignError(f"{p.name}: {e}") from None


CAMPAIGN_DIR = Path(__file__).resolve().parent / "campaigns"

# ----------------------------------------------------------------------------------------------
# Case files (a small TOML writer: tables of numbers, strings, booleans and lists)

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise CampaignError(f"{where}: TOML has no {v}")
        return repr(v)  # shortest text that reads back as the same double
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x, where) for x in v) + "]"
    raise CampaignError(f"{where}: cannot write {type(v).__name__} {v!r} to TOML")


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
                raise CampaignError(f"{k}.{kk}: nested tables are not written")
            if vv is not None:
                lines.append(f"{_toml_key(kk)} = {_toml_value(vv, f'{k}.{kk}')}")
    return "\n".join(lines) + "\n"


def write_cases(spec: CampaignSpec, folder: str | Path, ids: Sequence[int] | None = None) -> int:
    """Write the scenario file of every case (or of ``ids``) into ``folder`` as
    ``<name>_<id>.toml``; files already there with the same text are left alone. Returns how
    many were written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = 0
    for i in range(spec.cases) if ids is None else ids:
        p = folder / f"{spec.case_name(i)}.toml"
        text = toml_text(spec.case(i))
        if p.is_file() and p.read_text(encoding="utf-8") == text:
            continue
        write_atomic(p, text)
        n += 1
    return n


# ----------------------------------------------------------------------------------------------
# One case on a worker: the flat row

#: Points of the planned contact path kept per case (the report's overlay).
PATH_POINTS = 400
#: Columns that are not reproducible (wall clock, where it ran).
TIMING_COLUMNS = ("seconds", "cpu_seconds", "t_robot", "t_planning", "t_playback", "t_checks",
                  "t_closed_loop", "worker")  # fmt: skip
_STAGES = {"robot": "t_robot", "planning": "t_planning", "playback": "t_playback",
           "checks": "t_checks", "closed loop": "t_closed_loop"}  # fmt: skip


def _schema_fields() -> list[tuple[str, str]]:
    """(column, kind) of a row, kind one of float, int, bool, str, list (of float32)."""
    cols = [("case_id", "int"), ("name", "str"), ("seed", "int"), ("spec_hash", "str")]
    cols += [(f"start_{n}", "float") for n in STATE_NAMES]
    cols += [(f"goal_{n}", "float") for n in STATE_NAMES]
    cols += [("distance", "float"), ("heading_change", "float")]
    cols += [(f"{COLUMN_PREFIXES[s]}_{o.name}", o.kind) for s, cls in SECTIONS.items()
             for o in options_of(cls)]  # fmt: skip
    cols += [("status", "str"), ("passed", "bool"), ("lost", "bool"), ("cause", "str"),
             ("error", "str"), ("traceback", "str"),
             ("model_k", "float"), ("model_c", "float"), ("model_R", "float"),
             ("planner_k", "float"),
             ("plan_status", "str"), ("plan_converged", "bool"),
             ("plan_iterations_heading", "int"), ("plan_iterations_position", "int"),
             ("plan_duration", "float"), ("plan_final_error", "float"),
             ("plan_position_error", "float"),
             ("playback_status", "str"), ("time_scale", "float"), ("steps", "int"),
             ("checks_passed", "bool"), ("final_error", "float")]  # fmt: skip
    cols += [(f"final_error_{n}", "float") for n in STATE_NAMES]
    cols += [("max_error", "float"), ("fidelity_error", "float"), ("goal_error", "float"),
             ("goal_position_error", "float"), ("slip_max", "float"), ("slip_rms", "float"),
             ("momentum_drift", "float"), ("realisability_residual", "float"),
             ("gates_passed", "bool"), ("friction_demand_max", "float"),
             ("plan_warnings", "str"), ("closed_loop_status", "str"), ("closed_loop_iterations", "int"),
             ("closed_loop_goal_error", "float"), ("closed_loop_passed", "bool"),
             ("path_theta", "list"), ("path_phi", "list"), ("path_x", "list"),
             ("path_y", "list")]  # fmt: skip
    cols += [(c, "str" if c == "worker" else "float") for c in TIMING_COLUMNS]
    return cols


#: (column, kind) of every row, in column order.
COLUMNS: tuple[tuple[str, str], ...] = tuple(_schema_fields())


def arrow_schema():
    """The Parquet schema of the rows (:data:`COLUMNS`)."""
    import pyarrow as pa

    types = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string(),
             "list": pa.list_(pa.float32())}  # fmt: skip
    return pa.schema([(name, types[kind]) for name, kind in COLUMNS])


def _coerce(v: Any, kind: str) -> Any:
    """A value of the column's kind, or None (a bad drawn value must not break the schema)."""
    if v is None:
        return None
    try:
        if kind == "float":
            return None if isinstance(v, bool) else float(v)
        if kind == "int":
            return None if isinstance(v, bool | float) else int(v)
        if kind == "bool":
            return v if isinstance(v, bool) else None
        if kind == "str":
            return v if isinstance(v, str) else str(v)
    except (TypeError, ValueError):
        return None
    return v


def input_columns(case: dict) -> dict[str, Any]:
    """The inputs of a case (its scenario dict) as flat columns, with the scenario's defaults."""
    sc = case["scenario"]
    row: dict[str, Any] = {"case_id": case["case_id"], "name": sc.get("name"),
                           "seed": case.get("seed"), "spec_hash": case.get("spec_hash")}  # fmt: skip
    start, goal = list(sc.get("start", [None] * 5)), list(sc.get("goal", [None] * 5))
    for j, n in enumerate(STATE_NAMES):
        row[f"start_{n}"], row[f"goal_{n}"] = start[j], goal[j]
    try:
        d = wrapped_difference(np.asarray(goal, float), np.asarray(start, float))
        row["distance"] = math.hypot(float(d[3]), float(d[4]))
        row["heading_change"] = abs(float(d[2]))
    except (TypeError, ValueError):
        pass
    for section, cls in SECTIONS.items():
        given = sc.get(section, {})
        for o in options_of(cls):
            row[f"{COLUMN_PREFIXES[section]}_{o.name}"] = given.get(o.name, o.default)
    return row


def _planned_path(plan, n: int = PATH_POINTS) -> dict[str, list[float]]:
    t = np.linspace(0.0, plan.duration, n) if plan.duration > 0 else np.zeros(1)
    s = plan.sample(t).state.astype(np.float32)
    return {"path_theta": s[:, 0].tolist(), "path_phi": s[:, 1].tolist(),
            "path_x": s[:, 3].tolist(), "path_y": s[:, 4].tolist()}  # fmt: skip


def outcome_columns(run) -> dict[str, Any]:
    """The outcome of one :class:`~sphere_rotors.pipeline.PipelineResult` as flat columns."""
    res, pb, rep = run.plan, run.playback, run.checks
    iters = {p.name: p.iterations for p in res.parts}
    mp = run.robot.physical
    row: dict[str, Any] = {
        "status": "passed" if run.passed else "failed", "passed": run.passed, "lost": False,
        "cause": run.cause, "model_k": mp.k, "model_c": mp.c, "model_R": mp.R,
        "planner_k": run.robot.planner_params.k,
        "plan_status": res.status.value, "plan_converged": res.converged,
        "plan_iterations_heading": iters.get("heading", 0),
        "plan_iterations_position": iters.get("position", 0),
        "plan_duration": res.duration, "plan_final_error": res.final_error,
        "plan_position_error": res.position_error,
        "playback_status": pb.status.value, "time_scale": pb.time_scale,
        "steps": len(pb.trace) - 1, "checks_passed": rep.passed,
        "final_error": max(rep.final_error), "max_error": max(rep.max_error),
        "fidelity_error": max(rep.fidelity_error), "goal_error": max(run.goal_error),
        "goal_position_error": math.hypot(run.goal_error[3], run.goal_error[4]),
        "slip_max": rep.slip_max, "slip_rms": rep.slip_rms,
        "momentum_drift": rep.momentum_drift,
        "realisability_residual": rep.realisability_residual,
    }  # fmt: skip
    for j, n in enumerate(STATE_NAMES):
        row[f"final_error_{n}"] = rep.final_error[j]
    # The whole-run gates (every sample, slip, measured friction demand) where the checks have them.
    row["gates_passed"] = getattr(rep, "gates_passed", None)
    row["friction_demand_max"] = getattr(rep, "friction_demand_max", None)
    row["plan_warnings"] = "; ".join(res.warnings)
    cl = run.closed_loop
    if cl is not None:
        row.update(closed_loop_status=cl.status.value, closed_loop_iterations=cl.iterations,
                   closed_loop_goal_error=max(cl.errors),
                   closed_loop_passed=run.closed_loop_passed)  # fmt: skip
    row.update(_planned_path(res.plan))
    for stage, col in _STAGES.items():
        row[col] = run.timings.get(stage)
    return row


def finish_row(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with every column of :data:`COLUMNS` (missing ones None), coerced to its kind."""
    out = {}
    for name, kind in COLUMNS:
        v = row.get(name)
        if kind == "list":
            out[name] = [] if v is None else [float(x) for x in v]
        else:
            out[name] = _coerce(v, kind)
    if out["passed"] is None:
        out["passed"] = False
    if out["lost"] is None:
        out["lost"] = False
    return out


def run_case(case: dict) -> dict[str, Any]:
    """Run one case on this process and return its row; never raises (Dask worker function).

    ``case``: ``case_id``, ``seed``, ``spec_hash`` and ``scenario`` (the scenario dict).
    """
    from ..simulation.pipeline import run_pipeline

    wall, cpu = time.perf_counter(), time.process_time()
    row = input_columns(case)
    try:
        scenario = parse_scenario(case["scenario"], name=row["name"] or "case")
        row.update(outcome_columns(run_pipeline(scenario)))
    except Exception as exc:  # a case's crash is a row, never a lost campaign
        row.update(status="error", passed=False, error=f"{type(exc).__name__}: {exc}",
                   cause=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=8))  # fmt: skip
    row["seconds"] = time.perf_counter() - wall
    row["cpu_seconds"] = time.process_time() - cpu
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return finish_row(row)


def lost_row(case: dict, exc: BaseException) -> dict[str, Any]:
    """The row of a case whose task never returned (its workers died ``allowed-failures``
    times, or the task itself failed); ``lost`` rows are computed again on resume."""
    row = input_columns(case)
    row.update(status="error", passed=False, lost=True, error=f"{type(exc).__name__}: {exc}",
               cause=f"lost: {type(exc).__name__}: {exc}")  # fmt: skip
    return finish_row(row)


# ----------------------------------------------------------------------------------------------
# The Dask engine (shared with `validate`)

#: Default port of a local cluster's dashboard (bound to 127.0.0.1; another is taken if busy).
DASHBOARD_PORT = 8787
#: Default task retries (a task that raised; a worker's death reschedules it by itself, up to
#: the scheduler's ``distributed.scheduler.allowed-failures``).
DEFAULT_RETRIES = 2


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def dask_client(
    scheduler: str | None = None,
    workers: int | None = None,
    *,
    dashboard: bool = True,
    dashboard_port: int = DASHBOARD_PORT,
    say: Callable[[str], None] | None = None,
) -> Iterator[Any]:
    """A ``dask.distributed.Client``: of the cluster at ``scheduler``, or of a new
    ``LocalCluster`` of ``workers`` processes (default: the machine's cores) with one thread
    each, bound to 127.0.0.1, its dashboard on 127.0.0.1 (``dashboard=False``: none). Both are
    closed on exit. ``say`` receives the dashboard line."""
    from dask.distributed import Client, LocalCluster

    say = say or (lambda _m: None)
    if scheduler is not None:
        client = Client(scheduler)
        try:
            say(f"scheduler {scheduler}; dashboard {client.dashboard_link}")
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # The scheduler serves HTTP (health, metrics; the dashboard when bokeh is installed) even
    # when asked for no dashboard: without one, a free port, always on loopback.
    show = dashboard and _has_bokeh()
    address = f"127.0.0.1:{dashboard_port if show else 0}"
    cluster = LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=address, silence_logs=logging.ERROR,
    )  # fmt: skip
    try:
        client = Client(cluster)
        try:
            if show:
                say(
                    f"local cluster: {n} worker process{'es' if n > 1 else ''}; dashboard "
                    f"{client.dashboard_link}"
                )
            elif dashboard:
                say(
                    f"local cluster: {n} worker process{'es' if n > 1 else ''}; no dashboard "
                    "(install bokeh for it)"
                )
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_on_dask(
    client: Any,
    fn: Callable[[Any], Any],
    args: Sequence[Any],
    *,
    prefix: str = "task",
    retries: int = DEFAULT_RETRIES,
) -> Generator[tuple[int, Any, BaseException | None], None, None]:
    """Submit ``fn(arg)`` for every arg and yield ``(index, result, None)`` as they finish, or
    ``(index, None, exception)`` for a task that failed for good. Unfinished tasks are cancelled
    when the generator is closed (an interrupt)."""
    from dask.distributed import as_completed

    token = os.urandom(4).hex()  # keys unique per call (a client may run several)
    futures = {}
    for i, a in enumerate(args):
        fut = client.submit(fn, a, key=f"{prefix}-{i:06d}-{token}", retries=retries, pure=False)
        futures[fut] = i
    try:
        for fut in as_completed(list(futures)):
            i = futures.pop(fut)
            try:
                result, exc = fut.result(), None
            except Exception as e:
                result, exc = None, e
            fut.release()
            yield i, result, exc
    finally:
        if futures:
            client.cancel(list(futures))


class ProgressBar:
    """A tqdm bar (on stderr) with passed / failed / error counts and tqdm's ETA."""

    def __init__(self, total: int, *, initial: int = 0, desc: str = "cases", unit: str = "case",
                 enabled: bool = True) -> None:  # fmt: skip
        from tqdm import tqdm

        self.counts = {"passed": 0, "failed": 0, "error": 0}
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr,
                        disable=not enabled, dynamic_ncols=True, smoothing=0.05)  # fmt: skip
        self.bar.set_postfix(self.counts, refresh=False)

    def update(self, status: str) -> None:
        key = status if status in self.counts else "error"
        self.counts[key] += 1
        self.bar.set_postfix(self.counts, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


# ----------------------------------------------------------------------------------------------
# The result store: Parquet part files, consolidated at the end

RESULTS_FILE = "results.parquet"
PARTS_DIR = "results"
STATE_FILE = "campaign.json"
_PART = re.compile(r"part-(\d{5,})\.parquet")


class ResultStore:
    """The rows of a campaign in ``out``: part files ``results/part-XXXXX.parquet`` (each
    written to a temporary name and moved into place) and the consolidated ``results.parquet``.

    A case may appear more than once (a lost row recomputed, a crash between consolidation and
    the removal of the parts); :meth:`table` keeps, per case id, the last row that is not lost.
    """

    def __init__(self, out: Path, spec_hash: str) -> None:
        self.out = Path(out)
        self.parts = self.out / PARTS_DIR
        self.hash = spec_hash

    def _part_files(self) -> list[Path]:
        if not self.parts.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.parts.iterdir()
                 if (m := _PART.fullmatch(p.name))]  # fmt: skip
        return [p for _, p in sorted(found)]

    def _read(self, path: Path):
        import pyarrow.parquet as pq

        t = pq.read_table(path)
        meta = t.schema.metadata or {}
        got = meta.get(b"spec_hash", b"").decode()
        if got != self.hash:
            raise CampaignError(
                f"{path}: written for another spec (hash {got[:12] or '?'}, this spec "
                f"{self.hash[:12]}); use a new --out"
            )
        # Columns in this version's order (a folder written by a version that ordered the
        # option columns differently resumes: the names and types are the same).
        names = arrow_schema().names
        return t.select(names) if set(t.column_names) == set(names) else t

    def table(self, cases: int | None = None):
        """Every row, one per case id (sorted), optionally only ids below ``cases``."""
        import pyarrow as pa

        files = [self.out / RESULTS_FILE] if (self.out / RESULTS_FILE).is_file() else []
        files += self._part_files()
        schema = arrow_schema()
        if not files:
            return schema.empty_table()
        tables = [self._read(p) for p in files]
        t = pa.concat_tables(tables, promote_options="default")
        ids = t.column("case_id").to_pylist()
        lost = t.column("lost").to_pylist()
        keep: dict[int, int] = {}
        for j, (cid, is_lost) in enumerate(zip(ids, lost, strict=True)):
            if cases is not None and cid >= cases:
                continue
            prev = keep.get(cid)
            if prev is None or not is_lost or lost[prev]:
                keep[cid] = j
        order = [keep[c] for c in sorted(keep)]
        return t.take(pa.array(order, type=pa.int64()))

    def done(self) -> set[int]:
        """Case ids with a row that is not lost."""
        t = self.table()
        return {c for c, lo in zip(t.column("case_id").to_pylist(), t.column("lost").to_pylist(),
                                   strict=True) if not lo}  # fmt: skip

    def append(self, rows: list[dict]) -> Path | None:
        """Write ``rows`` as the next part file (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return None
        self.parts.mkdir(parents=True, exist_ok=True)
        files = self._part_files()
        seq = int(_PART.fullmatch(files[-1].name).group(1)) + 1 if files else 0  # type: ignore[union-attr]
        path = self.parts / f"part-{seq:05d}.parquet"
        table = pa.Table.from_pylist(rows, schema=self._schema())
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path

    def _schema(self):
        return arrow_schema().with_metadata({"spec_hash": self.hash, "version": __version__})

    def consolidate(self, cases: int) -> Path:
        """Write every row into ``results.parquet`` (sorted by case id) and remove the parts."""
        import pyarrow.parquet as pq

        parts = self._part_files()
        table = self.table(cases).cast(self._schema())
        path = self.out / RESULTS_FILE
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        for p in parts:
            p.unlink(missing_ok=True)
        return path


def read_results(out: str | Path):
    """The consolidated rows of the campaign in ``out`` (a pyarrow Table, one row per case)."""
    out = Path(out)
    state = _read_state(out)
    if state is None:
        raise CampaignError(f"{out}: no {STATE_FILE} (not a campaign folder)")
    return ResultStore(out, state["spec_hash"]).table(state["cases"])


def _read_state(out: Path) -> dict | None:
    p = out / STATE_FILE
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise CampaignError(f"{p}: unreadable ({e})") from None


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """One campaign process per folder (an advisory lock on ``out/.lock``)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise CampaignError(f"--out {str(out)!r}: another campaign is running there") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _check_new_folder(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(p.name != ".lock" for p in out.iterdir())):
        raise CampaignError(
            f"--out {str(out)!r} exists and is not a campaign folder: choose a new one"
        )


def prepare_folder(spec: CampaignSpec, out: Path) -> dict:
    """Create or check the campaign folder: a new one gets ``campaign.json`` (spec, hash, seed);
    an existing one must hold the same spec (else :class:`CampaignError`)."""
    state = _read_state(out) if out.is_dir() else None
    if state is None:
        _check_new_folder(out)
        state = {"name": spec.name, "spec_hash": spec.hash, "seed": spec.seed,
                 "cases": spec.cases, "spec": spec.data, "spec_version": SPEC_VERSION,
                 "sphere_rotors": __version__}  # fmt: skip
    elif state.get("spec_hash") != spec.hash:
        raise CampaignError(
            f"--out {str(out)!r} holds a campaign of another spec (hash "
            f"{str(state.get('spec_hash'))[:12]}, this spec {spec.hash[:12]}): the spec changed; "
            "use a new --out, or restore the spec"
        )
    state["cases"] = spec.cases
    write_atomic(out / STATE_FILE, json_text(state))
    return state


# ----------------------------------------------------------------------------------------------
# Running a campaign


@dataclass(frozen=True)
class CampaignOutcome:
    """What :func:`run_campaign` did.

    Attributes
    ----------
    out : Path
    cases : int
        Cases of the spec.
    skipped : int
        Cases already done when the run started (resume).
    computed : int
        Cases computed by this run (rows written, lost ones included).
    counts : dict
        ``passed``, ``failed``, ``error`` over the rows written by this run.
    complete : bool
        Every case has a row that is not lost.
    interrupted : bool
    seconds : float
        Wall time from the first submission to the last row.
    """

    out: Path
    cases: int
    skipped: int
    computed: int
    counts: dict[str, int]
    complete: bool
    interrupted: bool
    seconds: float


def run_campaign(
    spec: CampaignSpec,
    out: str | Path,
    *,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    limit: int | None = None,
    batch: int = 16,
    flush_seconds: float = 10.0,
    retries: int = DEFAULT_RETRIES,
    progress: bool = True,
    dashboard: bool = True,
    write_case_files: bool = True,
    say: Callable[[str], None] | None = None,
) -> CampaignOutcome:
    """Run the cases of ``spec`` that ``out`` does not have yet; stream rows to ``out``.

    Parameters
    ----------
    client : dask.distributed.Client, optional
        Use this client (else one is made: ``scheduler``, or a local cluster of ``workers``).
    limit : int, optional
        Compute at most this many new cases, then stop (a slice of the campaign; resume later).
    batch, flush_seconds : int, float
        Rows are written as a part file every ``batch`` rows or ``flush_seconds``, and on any
        exit (an interrupt included).
    retries : int
        Dask task retries.
    """
    say = say or (lambda _m: None)
    out = Path(out)
    if not (out.is_dir() and _read_state(out) is not None):
        _check_new_folder(out)  # before the lock file is made in it
    with _locked(out):
        prepare_folder(spec, out)
        if write_case_files:
            write_cases(spec, out / "cases")
        store = ResultStore(out, spec.hash)
        done = store.done()
        todo = [i for i in range(spec.cases) if i not in done]
        if limit is not None:
            todo = todo[:limit]
        skipped = len(done & set(range(spec.cases)))
        payloads = [{"case_id": i, "seed": spec.seed, "spec_hash": spec.hash,
                     "scenario": spec.case(i)} for i in todo]  # fmt: skip
        counts = {"passed": 0, "failed": 0, "error": 0}
        pending: list[dict] = []
        interrupted = False
        t0 = time.perf_counter()
        last_flush = t0
        bar = ProgressBar(spec.cases, initial=skipped, enabled=progress)

        def flush() -> None:
            nonlocal last_flush
            store.append(pending)
            pending.clear()
            last_flush = time.perf_counter()

        if skipped:
            say(f"resuming: {skipped} of {spec.cases} cases already done")
        try:
            if payloads:
                ctx = (contextlib.nullcontext(client) if client is not None else
                       dask_client(scheduler, workers, dashboard=dashboard, say=say))  # fmt: skip
                with ctx as cl:
                    t0 = time.perf_counter()
                    results = run_on_dask(cl, run_case, payloads, prefix="case", retries=retries)
                    try:
                        for j, row, exc in results:
                            if exc is not None:
                                row = lost_row(payloads[j], exc)
                            pending.append(row)
                            counts[row["status"] if row["status"] in counts else "error"] += 1
                            bar.update(row["status"])
                            if (
                                len(pending) >= batch
                                or time.perf_counter() - last_flush >= flush_seconds
                            ):
                                flush()
                    finally:
                        results.close()
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            flush()
        seconds = time.perf_counter() - t0
        complete = not interrupted and len(store.done() & set(range(spec.cases))) == spec.cases
        if complete:
            store.consolidate(spec.cases)
    return CampaignOutcome(out=out, cases=spec.cases, skipped=skipped,
                           computed=sum(counts.values()), counts=counts, complete=complete,
                           interrupted=interrupted, seconds=seconds)  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Command line

DEFAULT_OUT = Path("out/campaigns")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``campaign``."""
    p.add_argument("spec", metavar="SPEC", help="campaign spec (.toml) or a shipped spec's name")
    p.add_argument("--out", type=Path,
                   help=f"campaign folder (default {DEFAULT_OUT}/<spec name>)")  # fmt: skip
    g = p.add_argument_group("where it runs")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786)")  # fmt: skip
    g.add_argument("--workers", type=int,
                   help="local cluster: worker processes (default: the machine's cores)")  # fmt: skip
    g.add_argument("--retries", type=int, default=DEFAULT_RETRIES,
                   help=f"Dask retries of a failed task (default {DEFAULT_RETRIES})")  # fmt: skip
    g.add_argument("--no-dashboard", action="store_true", help="local cluster without dashboard")
    g = p.add_argument_group("what it does")
    g.add_argument("--limit", type=int, help="compute at most N new cases, then stop")
    g.add_argument("--batch", type=int, default=16,
                   help="rows per Parquet part file (default 16; also flushed every 10 s)")  # fmt: skip
    g.add_argument("--write-cases", type=Path, metavar="DIR",
                   help="only write every case's scenario file into DIR, run nothing")  # fmt: skip
    g.add_argument("--no-report", action="store_true", help="do not write the report")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--json", action="store_true", help="print one JSON summary object")


def run(args: argparse.Namespace) -> int:
    """Run ``campaign``: exit 0 when every case has a row, 1 when some are missing (``--limit``,
    lost cases), 2 on bad input (or a changed spec), 130 when interrupted."""
    for name in ("workers", "batch", "limit"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UsageError(f"--{name} must be at least 1, got {v}")
    if args.retries < 0:
        raise UsageError(f"--retries must be at least 0, got {args.retries}")
    if args.scheduler and args.workers:
        raise UsageError("--workers is for the local cluster; with --scheduler the cluster "
                         "decides")  # fmt: skip
    spec = load_spec(args.spec)
    if args.write_cases is not None:
        n = write_cases(spec, args.write_cases)
        print(f"{spec.cases} case files in {args.write_cases} ({n} written)")
        return 0
    out = args.out or DEFAULT_OUT / spec.name

    def say(msg: str) -> None:
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)

    # SIGTERM arrives as KeyboardInterrupt (cli.main): the finished rows are written
    res = run_campaign(
        spec, out, scheduler=args.scheduler, workers=args.workers, limit=args.limit,
        batch=args.batch, retries=args.retries, progress=not args.no_progress,
        dashboard=not args.no_dashboard, say=say,
    )  # fmt: skip
    report = None
    if not args.no_report and not res.interrupted:
        from .report import write_report

        report = write_report(read_results(out), out / "report", spec=spec)
    summary = {"out": str(out), "cases": res.cases, "skipped": res.skipped,
               "computed": res.computed, **res.counts, "complete": res.complete,
               "interrupted": res.interrupted, "seconds": res.seconds,
               "results": str(out / RESULTS_FILE) if res.complete else str(out / PARTS_DIR),
               "report": None if report is None else str(report)}  # fmt: skip
    if args.json:
        print(json_text(summary, indent=None), end="")
    else:
        say(f"{res.computed} cases computed ({res.counts['passed']} passed, "
            f"{res.counts['failed']} failed, {res.counts['error']} errors) in "
            f"{res.seconds:.1f} s; {res.skipped} were already done")  # fmt: skip
        if res.interrupted:
            say(f"interrupted: rerun the same command to resume ({out})")
        elif not res.complete:
            say(f"incomplete: rerun the same command to compute the rest ({out})")
        else:
            say(f"results: {out / RESULTS_FILE}")
        if report is not None:
            say(f"report: {report}")
    if res.interrupted:
        return 130
    return 0 if res.complete else 1
