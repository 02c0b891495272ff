"""Batch validation: plan, play in MuJoCo, check (and steer closed loop) every scenario.

``sphere-rotors validate [SCENARIO ...] [--out DIR] [--json] [--jobs N]``. Per-coordinate lists are
in the order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ are modulo 2π. Exit code 0 when every scenario
passes, 1 when one fails (or crashes, recorded with its cause), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .atomic import write_all_atomic
from .cli import register_command
from .scenario import (
    ScenarioError,
    load_scenario,
    resolve_scenario_path,
    shipped_scenarios,
)

DEFAULT_OUT = Path("out/validation")
DEFAULT_JOBS = 2
#: Keys of a result that are timings (not reproducible).
TIMING_KEYS = ("seconds",)


def _floats(x) -> list[float]:
    return [float(v) for v in x]


def validate_scenario(path: str) -> dict:
    """Plan + playback + checks (+ closed loop) for one scenario; never raises.

    Returns a JSON-ready dict: ``name``, ``passed``, ``status`` (``passed``, ``failed`` or
    ``error``), ``cause``, ``plan`` (its status and ``final_state``), ``final_state`` (MuJoCo's),
    ``max_error`` / ``final_error`` between them (per-coordinate lists), the check figures, and
    ``closed_loop`` when the scenario asks for it (then ``passed`` is the closed loop's).
    """
    wall = time.perf_counter()
    out: dict = {"name": Path(path).stem, "path": str(path), "passed": False, "status": "error"}
    try:
        from .checks import check_run
        from .closed_loop import steer_closed_loop
        from .planner import plan_motion, wrapped_difference
        from .playback import play_plan

        sc = load_scenario(path)
        out["name"] = sc.name
        sim = sc.simulation
        if sim.time_scale is not None and not (
            math.isfinite(sim.time_scale) and sim.time_scale > 0
        ):
            raise ScenarioError(f"[simulation] time_scale: must be positive, got {sim.time_scale}")
        model = sc.mujoco_model()
        params = sc.planner_params()
        res = plan_motion(sc.start, sc.goal, params, sc.planner)
        out["plan"] = {
            "status": res.status.value, "final_state": _floats(res.final_state),
            "final_error": res.final_error, "duration": res.duration,
            "iterations": {p.name: p.iterations for p in res.parts},
        }  # fmt: skip
        pb = play_plan(res.plan, model, time_scale=sim.time_scale)
        rep = check_run(
            pb, model, tolerance=sim.tolerance, fidelity_tolerance=sim.fidelity_tolerance
        )
        out.update(
            final_state=_floats(pb.final_state),
            max_error=list(rep.max_error), final_error=list(rep.final_error),
            goal_error=[float(abs(v)) for v in wrapped_difference(pb.final_state, sc.goal)],
            fidelity_error=list(rep.fidelity_error), slip_max=rep.slip_max,
            slip_rms=rep.slip_rms, momentum_drift=rep.momentum_drift,
            realisability_residual=rep.realisability_residual,
            playback={"status": pb.status.value, "message": pb.message,
                      "time_scale": pb.time_scale, "steps": len(pb.trace) - 1,
                      "dt": pb.dt, "actuator": pb.actuator, "rest_height": pb.rest_height},
            tolerance=sim.tolerance, fidelity_tolerance=sim.fidelity_tolerance,
            checks_passed=rep.passed, reasons=list(rep.reasons),
        )  # fmt: skip
        passed = rep.passed and res.converged
        cause = (
            ""
            if passed
            else "; ".join(
                ([] if res.converged else [f"plan {res.status.value}: {res.message}"])
                + list(rep.reasons)
            )
        )
        if sim.closed_loop:
            cl = steer_closed_loop(
                sc.start, sc.goal, model, params, sc.planner, time_scale=pb.time_scale
            )
            cl_ok = cl.converged and max(cl.errors) <= sim.tolerance
            out["closed_loop"] = {
                "status": cl.status, "message": cl.message, "iterations": cl.iterations,
                "final_state": _floats(cl.final_state), "goal_error": _floats(cl.errors),
                "passed": cl_ok, "steps": len(cl.trace) - 1,
            }  # fmt: skip
            # With a wrong model the open loop is expected to miss: the bar is the closed loop.
            passed = cl_ok
            cause = "" if cl_ok else f"closed loop {cl.status}: {cl.message}; errors {cl.errors}"
        out["passed"] = bool(passed)
        out["status"] = "passed" if passed else "failed"
        out["cause"] = cause
    except Exception as exc:  # one scenario's crash must not stop the batch
        out["passed"] = False
        out["status"] = "error"
        out["cause"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=8)
    out["seconds"] = time.perf_counter() - wall
    return out


def run_validation(paths: list[str], *, jobs: int = DEFAULT_JOBS) -> list[dict]:
    """Validate ``paths`` in a process pool of ``jobs`` workers (each builds its own model);
    results in the given order."""
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    if jobs == 1 or len(paths) == 1:
        return [validate_scenario(p) for p in paths]
    with ProcessPoolExecutor(max_workers=min(jobs, len(paths))) as pool:
        return list(pool.map(validate_scenario, paths))


def _fmt(x, spec=".2e") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def table(results: list[dict]) -> str:
    """A Markdown table of the results."""
    head = ("| scenario | status | final error | max error | fidelity | slip max [m/s] | "
            "momentum drift | time scale | closed loop | cause |")  # fmt: skip
    lines = [head, "|" + "---|" * 10]
    for r in results:
        cl = r.get("closed_loop")
        cl_txt = "-" if not cl else f"{cl['status']} {_fmt(max(cl['goal_error']))}"
        pbk = r.get("playback", {})
        lines.append(
            f"| {r['name']} | {r['status']} | {_fmt(max(r['final_error']) if 'final_error' in r else None)}"
            f" | {_fmt(max(r['max_error']) if 'max_error' in r else None)}"
            f" | {_fmt(max(r['fidelity_error']) if 'fidelity_error' in r else None)}"
            f" | {_fmt(r.get('slip_max'))} | {_fmt(r.get('momentum_drift'))}"
            f" | {_fmt(pbk.get('time_scale'), 'g')} | {cl_txt} | {r.get('cause', '')[:160]} |"
        )
    return "\n".join(lines)


def write_reports(results: list[dict], out_dir: Path) -> tuple[Path, Path]:
    """``validation.json`` and ``validation.md`` in ``out_dir`` (atomically)."""
    out_dir = Path(out_dir)
    payload = {"passed": all(r["passed"] for r in results), "scenarios": results,
               "coordinates": ["theta", "phi", "psi", "x", "y"]}  # fmt: skip
    md = (
        "# MuJoCo validation\n\nPer coordinate (ϑ, ϕ, ψ, x, y), ϑ and ψ modulo 2π; largest shown. "
        "final/max error: MuJoCo vs the plan's prediction; fidelity: MuJoCo vs the reduced model "
        "driven by MuJoCo's rotor angles.\n\n" + table(results) + "\n"
    )
    jp, mp = out_dir / "validation.json", out_dir / "validation.md"
    write_all_atomic({jp: json.dumps(_finite(payload), indent=1, allow_nan=False), mp: md})
    return jp, mp


def _finite(x):
    """NaN and infinities as None (strict JSON), recursively."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def _json_summary(r: dict) -> dict:
    keys = ("name", "passed", "status", "cause", "final_state", "max_error", "final_error",
            "goal_error", "fidelity_error", "slip_max", "slip_rms", "momentum_drift",
            "realisability_residual", "playback", "closed_loop")  # fmt: skip
    out = {k: r[k] for k in keys if k in r}
    out["plan_final_state"] = r.get("plan", {}).get("final_state")
    return out


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario files or shipped names (default: all shipped)")  # fmt: skip
    p.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"report folder (default {DEFAULT_OUT})"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--jobs", type=int, default=DEFAULT_JOBS, help="worker processes (default 2)")


def _run(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {args.jobs}")
    paths = [str(resolve_scenario_path(s)) for s in args.scenarios] or [
        str(p) for p in shipped_scenarios()
    ]
    results = run_validation(paths, jobs=args.jobs)
    write_reports(results, args.out)
    ok = all(r["passed"] for r in results)
    if args.json:
        print(
            json.dumps(
                _finite({"passed": ok, "scenarios": [_json_summary(r) for r in results]}),
                allow_nan=False,
            )
        )
    else:
        print(table(results))
        print(f"\n{sum(r['passed'] for r in results)}/{len(results)} passed; reports in {args.out}")
    return 0 if ok else 1


register_command("validate", "plan, play in MuJoCo and check every scenario", _add_arguments, _run)
