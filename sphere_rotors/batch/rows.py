"""One campaign case as one flat row: the inputs (the case's scenario, with the defaults), the
outcome (the run's record, :meth:`~sphere_rotors.simulation.pipeline.PipelineResult.to_dict`,
flattened) and the timings; the Parquet schema of the rows."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..planning.plan import Plan
from ..planning.planner import PLANNERS
from ..planning.results import figure_of
from ..planning.schema import options_of
from ..planning.state import STATE_NAMES, STATE_UNITS, wrapped_difference
from ..planning.status import Verdict
from ..simulation.reports import CheckReport, GateReport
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
                  "t_closed_loop", "worker")  # fmt: skip
#: Figures of the checks a row holds as they are (their units are the checks' declarations).
CHECK_COLUMNS = ("slip_max", "slip_rms", "momentum_drift", "realisability_residual",
                 "friction_demand_max", "actuator_force_max", "correction_max")  # fmt: skip
#: Figures of the closed loop's gates a row holds, as ``closed_loop_<figure>``.
CLOSED_LOOP_GATES = ("slip_max", "friction_demand_max")
_STAGES = {"robot": "t_robot", "planning": "t_planning", "playback": "t_playback",
           "checks": "t_checks", "closed loop": "t_closed_loop"}  # fmt: skip


def _schema_fields() -> list[tuple[str, str]]:
    """(column, kind) of a row, kind one of float, int, bool, str, list (of float32)."""
    cols = [("case_id", "int"), ("name", "str"), ("seed", "int"), ("spec_hash", "str")]
    cols += [(f"start_{n}", "float") for n in STATE_NAMES]
    cols += [(f"goal_{n}", "float") for n in STATE_NAMES]
    cols += [("distance", "float"), ("heading_change", "float")]
    cols += [(c, o.kind if i is None else "float") for c, o, _, i in option_columns()]
    cols += [("status", "str"), ("passed", "bool"), ("lost", "bool"), ("cause", "str"),
             ("error", "str"), ("traceback", "str"),
             ("model_k", "float"), ("model_c", "float"), ("model_R", "float"),
             ("model_mu", "float"), ("planner_k", "float"),
             ("plan_status", "str"), ("plan_converged", "bool"), ("plan_method", "str"),
             ("planner", "str"),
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
             ("actuator_force_max", "float"), ("tracked", "bool"), ("correction_max", "float"),
             ("open_loop_max_error", "float"),
             ("plan_warnings", "str"), ("closed_loop_status", "str"), ("closed_loop_iterations", "int"),
             ("closed_loop_goal_error", "float"), ("closed_loop_passed", "bool"),
             ("closed_loop_tracking_error", "float"), ("closed_loop_gates_passed", "bool"),
             ("closed_loop_duration", "float"), ("closed_loop_slip_max", "float"),
             ("closed_loop_friction_demand_max", "float"), ("open_loop_reached", "bool"),
             ("path_theta", "list"), ("path_phi", "list"), ("path_x", "list"),
             ("path_y", "list")]  # fmt: skip
    cols += [(c, "str" if c == "worker" else "float") for c in TIMING_COLUMNS]
    return cols


#: (column, kind) of every row, in column order.
COLUMNS: tuple[tuple[str, str], ...] = tuple(_schema_fields())
#: Errors that are the largest over the five coordinates (R = 1 units).
_LARGEST = "rad or m (largest over ϑ, ϕ, ψ, x, y)"


def _column_units() -> dict[str, str]:
    """The unit of every numeric column of a row ("1": a ratio)."""
    units = {f"{w}_{n}": u for w in ("start", "goal", "final_error")
             for n, u in zip(STATE_NAMES, STATE_UNITS, strict=True)}  # fmt: skip
    units |= {c: o.unit or "1" for c, o, _, _ in option_columns()
              if o.kind in ("float", "int", "vector")}  # fmt: skip
    units |= {f"path_{n}": u for n, u in zip(STATE_NAMES, STATE_UNITS, strict=True)}
    units |= dict.fromkeys(("final_error", "max_error", "fidelity_error", "goal_error",
                            "plan_final_error", "closed_loop_goal_error", "open_loop_max_error",
                            "closed_loop_tracking_error"), _LARGEST)  # fmt: skip
    units |= dict.fromkeys(TIMING_COLUMNS[:-1], "s")
    units |= {"distance": "m", "heading_change": "rad", "model_k": "1", "model_c": "1",
              "model_R": "m", "model_mu": "1", "planner_k": "1", "plan_duration": "s",
              "plan_position_error": "m", "time_scale": "1", "steps": "steps",
              "goal_position_error": "m", "plan_iterations_heading": "iterations",
              "plan_iterations_position": "iterations", "closed_loop_iterations": "iterations",
              "closed_loop_duration": "s"}  # fmt: skip
    units |= {k: figure_of(CheckReport, k).unit for k in CHECK_COLUMNS}
    units |= {f"closed_loop_{k}": figure_of(GateReport, k).unit for k in CLOSED_LOOP_GATES}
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
    pl, pb, model = rec["plan"], rec["playback"], rec["model"]
    goal = rec["goal_error"]
    row: dict[str, Any] = {
        "status": rec["status"], "passed": rec["passed"], "lost": False, "cause": rec["cause"],
        "model_k": model["k"], "model_c": model["c"], "model_R": model["R"],
        "model_mu": rec["mu"], "planner_k": model["planner_k"], "plan_status": pl["status"],
        "plan_converged": pl["status"] == "converged", "plan_method": pl.get("method"),
        "planner": pl.get("planner") or PLANNERS.get(pl.get("method") or ""),
        "plan_iterations_heading": pl["iterations"].get("heading", 0),
        "plan_iterations_position": pl["iterations"].get("position", 0),
        "plan_duration": pl["duration"], "plan_final_error": pl["final_error"],
        "plan_position_error": pl["position_error"],
        "playback_status": pb["status"], "time_scale": pb["time_scale"], "steps": pb["steps"],
        "checks_passed": rec["checks_passed"], "final_error": max(rec["final_error"]),
        "max_error": max(rec["max_error"]), "fidelity_error": max(rec["fidelity_error"]),
        "goal_error": max(goal), "goal_position_error": math.hypot(goal[3], goal[4]),
        "gates_passed": rec["gates_passed"], "plan_warnings": "; ".join(pl["warnings"]),
        "open_loop_reached": rec["open_loop_reached"],
        "tracked": pb.get("tracked", False),
    }  # fmt: skip
    cmax = rec.get("correction_max")
    if cmax is not None and math.isfinite(cmax):  # NaN: an open-loop run, nothing corrected
        row["correction_max"] = cmax
    if rec.get("open_loop") is not None:
        row["open_loop_max_error"] = max(rec["open_loop"]["max_error"])
    for key in CHECK_COLUMNS[:-1]:  # correction_max: above
        row[key] = rec[key]
    for j, n in enumerate(STATE_NAMES):
        row[f"final_error_{n}"] = rec["final_error"][j]
    cl = rec.get("closed_loop")
    if cl is not None:
        row.update(closed_loop_status=cl["status"],
                   closed_loop_iterations=cl["iterations"]["plans"],
                   closed_loop_goal_error=max(cl["goal_error"]), closed_loop_passed=cl["passed"],
                   closed_loop_tracking_error=max(cl["tracking_error"]),
                   closed_loop_gates_passed=cl["gates_passed"],
                   closed_loop_duration=cl["duration"])  # fmt: skip
        row.update({f"closed_loop_{k}": cl[k] for k in CLOSED_LOOP_GATES})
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
