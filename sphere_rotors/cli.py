"""Command line: ``sphere-rotors plan | analyze | validate | play``.

Bad input prints ``error: ...`` naming the problem and exits with code 2; no tracebacks.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace

from .params import ParameterError, RobotParams
from .scenario import Scenario, ScenarioError, eval_expression, load_scenario

EXIT_BAD_INPUT = 2

#: Subcommands registered by other modules: name -> (add_arguments, run).
_EXTRA: dict[str, tuple[str, Callable, Callable]] = {}


class UsageError(ValueError):
    """Bad command-line input."""


def _state_arg(text: str) -> tuple[float, ...]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    if len(parts) != 5:
        raise argparse.ArgumentTypeError(
            f"expected 5 comma-separated values ϑ,ϕ,ψ,x,y, got {text!r}"
        )
    try:
        vals = tuple(eval_expression(p, "state") for p in parts)
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return vals


def _float_arg(text: str) -> float:
    try:
        return eval_expression(text, "value")
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _add_robot_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("robot (override the scenario / model)")
    g.add_argument(
        "--k", type=_float_arg, help="inertia ratio k = Jxx/Jzz (0: hypothetical kinematic case)"
    )
    g.add_argument("--c", type=_float_arg, help="rotor ratio c = Jr/Jxx")
    g.add_argument("--R", type=_float_arg, help="radius of the sphere [m]")


def _add_planner_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("planner (override the scenario)")
    g.add_argument("--eta", type=_float_arg, help="step ratio η in (0, 1]")
    g.add_argument("--dT", type=_float_arg, help="time of one circle ΔT [s]")
    g.add_argument("--tol", type=_float_arg, help="stopping tolerance")
    g.add_argument("--max-iterations", type=int, help="iteration cap per part")
    g.add_argument("--timing", choices=("linear", "quintic"), help="timing law (remark 2)")
    g.add_argument(
        "--max-step", type=_float_arg, help="cap on one position step [m] (default: none)"
    )
    # Optimal refinement of the steering plan (sphere_rotors/refine.py).
    g.add_argument("--optimize", choices=("rotor_effort", "rolling_distance", "peak_rotor_speed"),
                   help="refine the converged plan for this measure (default: none)")  # fmt: skip
    g.add_argument("--max-theta", type=_float_arg, help="refinement margin |ϑ|, |ϕ| <= this [rad]")
    g.add_argument("--refine-duration", type=_float_arg, help="duration of the refined plan [s]")
    g.add_argument("--max-rotor-speed", type=_float_arg,
                   help="rotor speed limit [rad/s]: refined plan of minimum duration")  # fmt: skip


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario named on the command line (or built from --start/--goal), with overrides."""
    if getattr(args, "scenario", None):
        if args.start is not None or args.goal is not None:
            raise UsageError("give either a scenario file or --start/--goal, not both")
        sc = load_scenario(args.scenario)
    else:
        if args.start is None or args.goal is None:
            raise UsageError("give a scenario file, or both --start and --goal")
        from .planner import check_state

        sc = Scenario(
            name="command_line",
            start=tuple(check_state("start", args.start)),
            goal=tuple(check_state("goal", args.goal)),
        )
    robot = {k: getattr(args, k) for k in ("k", "c", "R") if getattr(args, k, None) is not None}
    if robot:
        sc = replace(sc, robot=replace(sc.robot, **robot))
    opts = {
        key: getattr(args, attr)
        for key, attr in (("eta", "eta"), ("dT", "dT"), ("tol", "tol"),
                          ("max_iterations", "max_iterations"), ("timing", "timing"),
                          ("max_step", "max_step"), ("optimize", "optimize"),
                          ("max_theta", "max_theta"), ("refine_duration", "refine_duration"),
                          ("max_rotor_speed", "max_rotor_speed"))
        if getattr(args, attr, None) is not None
    }  # fmt: skip
    if opts:
        sc = replace(sc, planner=replace(sc.planner, **opts))
    return sc


def _robot_params_for_planning(sc: Scenario) -> RobotParams:
    r = sc.robot
    if r.k is not None and r.c is not None:  # fully given: no model needed
        return RobotParams(
            R=1.0 if r.R is None else r.R, k=r.k, c=r.c, source="command line / scenario"
        )
    return sc.robot_params()


def _cmd_plan(args: argparse.Namespace) -> int:
    from .planner import plan_motion

    sc = scenario_from_args(args)
    params = _robot_params_for_planning(sc)
    result = plan_motion(sc.start, sc.goal, params, sc.planner)
    if args.json:
        out = result.to_dict()
        out["scenario"] = sc.name
        print(json.dumps(out, allow_nan=False))
    else:
        print(f"scenario   {sc.name}  ({params.label})")
        print(f"status     {result.status.value}: {result.message}")
        for part in result.parts:
            es = ", ".join(f"{v:+.6f}" for v in part.end_state)
            print(
                f"  {part.name:<14} {part.iterations:>3} iterations  {part.duration:8.2f} s  end ({es})"
            )
        fs = ", ".join(f"{v:+.6f}" for v in result.final_state)
        print(f"final      ({fs})")
        print(f"error      {result.final_error:.3e} (largest per coordinate)")
        print(
            f"duration   {result.duration:.2f} s of motion, planned in {result.plan_seconds * 1e3:.1f} ms"
        )
        q = result.quality()
        print(f"quality    rolling {q.rolling_distance:.3f} m, effort x T {q.rotor_effort:.4g}, "
              f"peak rotor speed {q.peak_rotor_speed:.4g} rad/s, max |ϑ| {q.max_abs_theta:.4f}")  # fmt: skip
        for w in result.warnings:
            print(f"warning    {w}")
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .controllability import analyze

    params = RobotParams(R=args.R if args.R is not None else 1.0,
                         k=args.k if args.k is not None else 2.5, c=1.0)  # fmt: skip
    rep = analyze(args.state, params)
    if args.json:
        print(json.dumps(rep.to_dict(), allow_nan=False))
    else:
        print(f"state               {rep.state}")
        print(f"on singular line    {rep.on_singular_line}")
        print(f"rank g1..g5         {rep.rank_g12345}")
        print(f"rank with [g1,g4]   {rep.rank_with_h6}")
        print(f"growth vector       {rep.growth_vector}")
        print(f"degree of nonholonomy {rep.degree_of_nonholonomy}")
        print(f"controllable        {rep.controllable}")
    return 0


def register_command(name: str, help: str, add_arguments: Callable, run: Callable) -> None:
    """Register a subcommand implemented in another module (validate, play)."""
    _EXTRA[name] = (help, add_arguments, run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sphere-rotors",
        description="Motion planning for a spherical robot driven by two internal rotors "
        "(Morinaga, Svinin, Yamamoto, IEEE T-RO 2014), validated in MuJoCo.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan a state-to-state motion on the reduced model")
    p.add_argument("scenario", nargs="?", help="scenario file or shipped scenario name")
    p.add_argument("--start", type=_state_arg, help="start state ϑ,ϕ,ψ,x,y (e.g. 0,0,3*pi/4,2,2)")
    p.add_argument("--goal", type=_state_arg, help="goal state ϑ,ϕ,ψ,x,y")
    _add_robot_options(p)
    _add_planner_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_plan)

    a = sub.add_parser("analyze", help="controllability analysis (Lie algebra rank) at a state")
    a.add_argument("--state", type=_state_arg, required=True, help="state ϑ,ϕ,ψ,x,y")
    a.add_argument("--k", type=_float_arg, help="inertia ratio k (default 2.5)")
    a.add_argument("--R", type=_float_arg, help="radius (default 1)")
    a.add_argument("--json", action="store_true", help="print one JSON object")
    a.set_defaults(func=_cmd_analyze)

    _load_extra_commands()
    for name, (help_, add_arguments, run) in _EXTRA.items():
        e = sub.add_parser(name, help=help_)
        add_arguments(e)
        e.set_defaults(func=run)
    return parser


def _load_extra_commands() -> None:
    import importlib

    for module in ("sphere_rotors.validation", "sphere_rotors.play"):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, ScenarioError, UsageError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # Run the package's module, not this __main__ copy: subcommands register into it.
    from sphere_rotors.cli import main as _main

    sys.exit(_main())
