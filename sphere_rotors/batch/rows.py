"""One campaign case as one flat row: the inputs (the case's scenario, with the defaults), the
outcome (the run's record, :meth:`~sphere_rotors.simulation.pipeline.PipelineResult.to_dict`,
flattened) and the timings; the Parquet schema of the rows."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..planning.plan import Plan
from ..planning.planner import PlanResult
from ..planning.results import figures_of
from ..planning.schema import options_of
from ..planning.state import STATE_NAMES, STATE_UNITS, wrapped_difference
from ..planning.status import Verdict
from ..simulation.loop_result import RealtimeResult
from ..simulation.pipeline import PipelineResult
from ..simulation.playback import Playback
from ..simulation.scenario import SECTIONS

#: Prefixes of the option columns in a row, per section.
COLUMN_PREFIXES = {"robot": "robot", "planner": "planner", "optimal": "optimal",
                   "simulation": "sim", "faults": "fault", "feedback": "feedback"}  # fmt: skip
#: Suffixes of the columns of a vector option (``robot_com_offset_x``, ...).
VECTOR_AXES = ("x", "y", "z")


def option_columns() -> list[tuple[str, Any, str, int | None]]:
    """(column, option, section, component) of every option column: one per scalar option
    (component None), one float column per component of a vector option."""
    out: list[tuple[str, Any, str, int | None]] = []
    for s, cls in SECTIONS.items():
        for o in options_of(cls):
            name = f"{COLUMN_PREFIXES[s]}_{o.name}"
            if o.kind == "vector":
                out += [(f"{name}_{a}", o, s, i) for i, a in enumerate(VECTOR_AXES)]
            else:
                out.append((name, o, s, None))
    return out


#: Points of the planned contact path kept per case (the report's overlay).
PATH_POINTS = 400
#: Columns that are not reproducible (wall clock, where it ran).
TIMING_COLUMNS = ("seconds", "cpu_seconds", "t_robot", "t_planning", "t_playback", "t_checks",
                  "t_closed_loop", "t_attribution", "attribution_cpu_seconds", "worker")  # fmt: skip
_STAGES = {"robot": "t_robot", "planning": "t_planning", "playback": "t_playback",
           "checks": "t_checks", "closed loop": "t_closed_loop",
           "attribution": "t_attribution"}  # fmt: skip
#: Errors that are the largest over the five coordinates (R = 1 units).
_LARGEST = "rad or m (largest over ϑ, ϕ, ψ, x, y)"


@dataclass(frozen=True)
class Column:
    """One outcome column of a row, read from the run's record
    (:meth:`~sphere_rotors.simulation.pipeline.PipelineResult.to_dict`).

    ``path`` is the dotted path of the value in the record (default: the column's name), and
    ``reduce`` what a row keeps of it (:data:`REDUCTIONS`: ``max`` over the coordinates, ...).
    A value the record does not have is left out (None in the row), unless ``default`` is set.
    The unit is the declared figure's (:data:`RECORD_FIGURES`), or the reduction's, or ``unit``.
    """

    name: str
    kind: str
    path: str = ""
    reduce: str = ""
    unit: str | None = None
    default: Any = None

    def read(self, rec: dict) -> Any:
        """The column's value in ``rec`` (None: none)."""
        value: Any = rec
        for key in (self.path or self.name).split("."):
            if not isinstance(value, dict) or key not in value:
                return self.default
            value = value[key]
        return value if value is None or not self.reduce else REDUCTIONS[self.reduce](value)

    def figure_unit(self) -> str:
        """The unit of the column (empty: not a number, or none)."""
        if self.kind not in ("float", "int"):
            return ""
        if self.unit is not None:
            return self.unit
        if self.reduce in REDUCED_UNITS:
            return REDUCED_UNITS[self.reduce]
        if self.reduce.startswith("at"):
            return STATE_UNITS[int(self.reduce[2:])]
        path = (self.path or self.name).split(".")
        section, key = (path[0], path[1]) if len(path) > 1 else ("", path[0])
        return next((f.unit for f in RECORD_FIGURES[section] if f.key == key), "")


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


#: What a row keeps of a record's value.
REDUCTIONS: dict[str, Any] = {
    "max": max, "hypot": lambda v: math.hypot(v[3], v[4]), "join": "; ".join,
    "converged": lambda status: status == "converged", "finite": _finite,
    **{f"at{j}": (lambda v, j=j: v[j]) for j in range(len(STATE_NAMES))},
}  # fmt: skip
#: The unit of a reduced value.
REDUCED_UNITS = {"max": _LARGEST, "hypot": "m"}
#: The declared figures of the record's sections (their units are the columns').
RECORD_FIGURES = {"": figures_of(PipelineResult), "plan": PlanResult.RECORD,
                  "playback": figures_of(Playback), "closed_loop": figures_of(RealtimeResult),
                  "model": PipelineResult.MODEL}  # fmt: skip

#: The outcome columns of a row, in column order.
OUTCOME: tuple[Column, ...] = (
    Column("status", "str"), Column("passed", "bool"), Column("lost", "bool", default=False),
    Column("cause", "str"), Column("error", "str"), Column("traceback", "str"),
    *(Column(f"model_{k}", "float", f"model.{k}") for k in ("k", "c", "R")),
    Column("model_mu", "float", "mu"), Column("planner_k", "float", "model.planner_k"),
    Column("plan_status", "str", "plan.status"),
    Column("plan_converged", "bool", "plan.status", "converged"),
    Column("plan_method", "str", "plan.method"), Column("planner", "str", "plan.planner"),
    *(Column(f"plan_iterations_{p}", "int", f"plan.iterations.{p}", default=0)
      for p in ("heading", "position")),
    Column("plan_duration", "float", "plan.duration"),
    Column("plan_final_error", "float", "plan.final_error", unit=_LARGEST),
    Column("plan_position_error", "float", "plan.position_error"),
    Column("playback_status", "str", "playback.status"),
    Column("time_scale", "float", "playback.time_scale"),
    Column("steps", "int", "playback.steps"), Column("checks_passed", "bool"),
    Column("final_error", "float", reduce="max"),
    *(Column(f"final_error_{n}", "float", "final_error", f"at{j}")
      for j, n in enumerate(STATE_NAMES)),
    Column("max_error", "float", reduce="max"), Column("fidelity_error", "float", reduce="max"),
    Column("goal_error", "float", reduce="max"),
    Column("goal_position_error", "float", "goal_error", "hypot"),
    *(Column(k, "float") for k in ("slip_max", "slip_rms", "momentum_drift",
                                   "realisability_residual")),
    Column("gates_passed", "bool"), Column("friction_demand_max", "float"),
    Column("actuator_force_max", "float"),
    Column("tracked", "bool", "playback.tracked", default=False),
    Column("correction_max", "float", reduce="finite"),  # NaN: an open loop, nothing corrected
    Column("open_loop_max_error", "float", "open_loop.max_error", "max"),
    Column("plan_warnings", "str", "plan.warnings", "join"),
    Column("closed_loop_status", "str", "closed_loop.status"),
    Column("closed_loop_iterations", "int", "closed_loop.iterations.plans", unit="iterations"),
    Column("closed_loop_goal_error", "float", "closed_loop.goal_error", "max"),
    Column("closed_loop_passed", "bool", "closed_loop.passed"),
    Column("closed_loop_tracking_error", "float", "closed_loop.tracking_error", "max"),
    Column("closed_loop_gates_passed", "bool", "closed_loop.gates_passed"),
    Column("closed_loop_duration", "float", "closed_loop.duration"),
    *(Column(f"closed_loop_{k}", "float", f"closed_loop.{k}") for k in ("slip_max",
                                                                        "friction_demand_max")),
    # The real-time loop's (None for the stop-and-replan loop).
    Column("closed_loop_loop", "str", "closed_loop.loop", default="stop"),
    *(Column(f"closed_loop_{k}", "float", f"closed_loop.{k}")
      for k in ("time_ratio", "realtime_factor", "replan_ms_median", "replan_ms_p99",
                "controller_cpu")),
    Column("closed_loop_overruns", "int", "closed_loop.overruns"),
    Column("closed_loop_fallback", "str", "closed_loop.fallback"),
    # The hold at the goal after convergence ([feedback] hold_time; NaN: no hold).
    *(Column(f"closed_loop_{k}", "float", f"closed_loop.{k}")
      for k in ("hold_time", "hold_max_error", "hold_headroom")),
    # The filter's accuracy against the truth (estimator = "eskf"; none on the raw path).
    *(Column(f"closed_loop_estimator_{k}", "float", f"closed_loop.estimator.{k}", unit=u)
      for k, u in (("attitude_rms", "rad"), ("attitude_p99", "rad"), ("position_rms", "m"),
                   ("position_p99", "m"))),
    Column("closed_loop_estimate_margin", "float", "closed_loop.estimate_margin", unit="rad, m"),
    Column("open_loop_reached", "bool"),
    # campaign --attribute: a failed case run again without each of its faults (null: not
    # asked, or the case passed; simulation/attribution.py).
    Column("attribution", "str", "attribution.line"),
    Column("attribution_gate", "str", "attribution.gate"),
    Column("attribution_passes_without", "str", "attribution.passes_without", "join"),
)  # fmt: skip


def _schema_fields() -> list[tuple[str, str]]:
    """(column, kind) of a row, kind one of float, int, bool, str, list (of float32)."""
    cols = [("case_id", "int"), ("name", "str"), ("seed", "int"), ("spec_hash", "str")]
    cols += [(f"start_{n}", "float") for n in STATE_NAMES]
    cols += [(f"goal_{n}", "float") for n in STATE_NAMES]
    cols += [("distance", "float"), ("heading_change", "float")]
    cols += [(c, o.kind if i is None else "float") for c, o, _, i in option_columns()]
    cols += [(c.name, c.kind) for c in OUTCOME]
    cols += [(f"path_{n}", "list") for n in ("theta", "phi", "x", "y")]
    cols += [(c, "str" if c == "worker" else "float") for c in TIMING_COLUMNS]
    return cols


#: (column, kind) of every row, in column order.
COLUMNS: tuple[tuple[str, str], ...] = tuple(_schema_fields())


def _column_units() -> dict[str, str]:
    """The unit of every numeric column of a row ("1": a ratio)."""
    units = {f"{w}_{n}": u for w in ("start", "goal")
             for n, u in zip(STATE_NAMES, STATE_UNITS, strict=True)}  # fmt: skip
    units |= {c: o.unit or "1" for c, o, _, _ in option_columns()
              if o.kind in ("float", "int", "vector")}  # fmt: skip
    units |= {f"path_{n}": u for n, u in zip(STATE_NAMES, STATE_UNITS, strict=True)}
    units |= dict.fromkeys(TIMING_COLUMNS[:-1], "s")
    units |= {"distance": "m", "heading_change": "rad"}
    units |= {c.name: unit for c in OUTCOME if (unit := c.figure_unit())}
    return units


#: Unit of every numeric column (Parquet field metadata ``unit``).
COLUMN_UNITS: dict[str, str] = _column_units()


def arrow_schema():
    """The Parquet schema of the rows (:data:`COLUMNS`); every numeric field carries its unit in
    its metadata (``field.metadata[b"unit"]``, :data:`COLUMN_UNITS`)."""
    import pyarrow as pa

    types = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string(),
             "list": pa.list_(pa.float32())}  # fmt: skip
    return pa.schema([
        pa.field(name, types[kind],
                 metadata={"unit": COLUMN_UNITS[name]} if name in COLUMN_UNITS else None)
        for name, kind in COLUMNS
    ])  # fmt: skip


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
    for column, o, section, i in option_columns():
        v = sc.get(section, {}).get(o.name, o.default)
        if i is not None:  # a vector's component (None where the value is not a vector)
            v = v[i] if isinstance(v, list | tuple) and len(v) > i else None
        row[column] = v
    return row


def _planned_path(plan: Plan, n: int = PATH_POINTS) -> dict[str, list[float]]:
    t = np.linspace(0.0, plan.duration, n) if plan.duration > 0 else np.zeros(1)
    s = plan.sample(t).state.astype(np.float32)
    return {"path_theta": s[:, 0].tolist(), "path_phi": s[:, 1].tolist(),
            "path_x": s[:, 3].tolist(), "path_y": s[:, 4].tolist()}  # fmt: skip


def outcome_columns(rec: dict, plan: Plan, timings: dict[str, float]) -> dict[str, Any]:
    """The outcome of one run as flat columns: its record ``rec``
    (:meth:`~sphere_rotors.simulation.pipeline.PipelineResult.to_dict`) flattened, errors as the
    largest over the coordinates, the planned contact path of ``plan`` and the stage
    ``timings``."""
    row: dict[str, Any] = {}
    for column in OUTCOME:
        value = column.read(rec)
        if value is not None:
            row[column.name] = value
    row.update(_planned_path(plan))
    for stage, col in _STAGES.items():
        row[col] = timings.get(stage)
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


def lost_row(case: dict, exc: BaseException) -> dict[str, Any]:
    """The row of a case whose task never returned (its workers died ``allowed-failures``
    times, or the task itself failed); ``lost`` rows are computed again on resume."""
    row = input_columns(case)
    row.update(status=Verdict.ERROR.value, passed=False, lost=True,
               error=f"{type(exc).__name__}: {exc}",
               cause=f"lost: {type(exc).__name__}: {exc}")  # fmt: skip
    return finish_row(row)
