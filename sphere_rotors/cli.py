"""Command line: ``sphere-rotors plan | analyze | validate | play | view | campaign``.

The exit code is the verdict (the table: docs/guide/command-line.md): 0 done, 1 failed (``plan``,
``play`` and ``validate`` alike for a plan that did not converge). Bad input prints ``error: ...``
naming the problem and exits with code 2; no tracebacks. A file that cannot be written (a full
disk, an I/O error) prints ``error: ...`` naming it and exits with code 1 (the output folders are
written all or nothing, so nothing half-written is left); an interrupt (Ctrl-C, SIGTERM) exits
with 130; a standard output closed by the reader (``| head``) ends the command quietly with 141
(128 + SIGPIPE, what a shell reports for such a pipe).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .extras import MissingExtraError
from .interrupts import EXIT_INTERRUPTED, stop_requested, stopping_on_signals
from .io.arguments import (
    EXIT_BAD_INPUT,
    UsageError,
    add_option_flags,
    float_arg,
    numeric_flags,
    option_values,
    path_arg,
    state_arg,
)
from .io.jsonio import json_text
from .io.scenario_files import Scenario, ScenarioError, load_scenario
from .io.untrusted import printable
from .planning.feedback import FeedbackOptions
from .planning.motion_options import MotionOptions
from .planning.params import ParameterError, RobotParams
from .planning.planner import PLANNER_LABELS, PlanResult
from .planning.planner_options import PlannerOptions
from .planning.schema import option_named
from .planning.state import STATE_SYMBOLS, branch_shift, check_state
from .simulation.faults import Faults
from .simulation.settings import RobotSettings
from .version import __version__

#: The ``[optimal]`` flags carry the section's name: ``--optimal-tol`` is not the planner's ``--tol``.
OPTIMAL = "optimal"


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    add_option_flags(p.add_argument_group("robot (override the scenario / model)"), RobotSettings)
    add_option_flags(p.add_argument_group("planner (override the scenario)"), PlannerOptions)
    add_option_flags(p.add_argument_group("minimum-time optimiser of method optimal (override the "
                                          "scenario's [optimal])"), MotionOptions, prefix=OPTIMAL)  # fmt: skip


def _overridden(options: Any, changes: dict[str, Any], section: str) -> Any:
    try:
        return replace(options, **changes) if changes else options
    except ParameterError as e:
        raise ScenarioError(f"[{section}] {e}") from None


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario named on the command line (or built from --start/--goal), with overrides."""
    if getattr(args, "scenario", None):
        if args.start is not None or args.goal is not None:
            raise UsageError("give either a scenario file or --start/--goal, not both")
        sc = load_scenario(args.scenario)
    else:
        if args.start is None or args.goal is None:
            raise UsageError("give a scenario file, or both --start and --goal")
        sc = Scenario(
            name="command_line",
            start=tuple(check_state("start", args.start)),
            goal=tuple(check_state("goal", args.goal)),
        )
    return replace(
        sc, robot=_overridden(sc.robot, option_values(args, RobotSettings), "robot"),
        planner=_overridden(sc.planner, option_values(args, PlannerOptions), "planner"),
        optimal=_overridden(sc.optimal, option_values(args, MotionOptions, prefix=OPTIMAL),
                            "optimal"),
    )  # fmt: skip


def _cmd_plan(args: argparse.Namespace) -> int:
    from .simulation.pipeline import parameter_note, plan_scenario, planner_params, robot_for

    sc = scenario_from_args(args)
    # The minimum-time motion needs the robot's limits; the hypothetical k = 0 has no robot.
    robot = robot_for(sc) if sc.robot.k != 0.0 else None
    params = planner_params(sc, robot)
    limits = None if robot is None else robot.time_limits(sc.simulation)
    result = plan_scenario(sc, params, limits)
    note = parameter_note(sc, params)
    if args.export is not None:
        from .io.atomic import write_atomic
        from .planning.replay import replay_export

        write_atomic(args.export, json_text(replay_export(result)))
    if args.json:
        out = result.to_dict()
        out["scenario"] = sc.name
        out["params_note"] = note
        print(json_text(out, indent=None), end="")
        return plan_exit_code(result)
    print(f"scenario   {sc.name}  ({params.label})")
    print(f"robot      {note}")
    print(f"status     {result.status.value} by {PLANNER_LABELS[result.planner]}: {result.message}")
    _print_parts(result)
    print(f"error      {result.final_error:.3e} (largest per coordinate)")
    print(
        f"duration   {result.duration:.2f} s of motion, planned in {result.plan_seconds * 1e3:.1f} ms"
    )
    q = result.quality()
    print(f"quality    rolling {q.rolling_distance:.3f} m, effort x T {q.rotor_effort:.4g}, "
          f"peak rotor speed {q.peak_rotor_speed:.4g} rad/s, max |ϑ| {q.max_abs_theta:.4f}")  # fmt: skip
    for w in result.warnings:
        print(f"warning    {w}")
    return plan_exit_code(result)


def plan_exit_code(result: PlanResult) -> int:
    """``plan``'s verdict, that of ``play`` and ``validate`` on the same plan: 0 when the plan
    converged, :data:`EXIT_FAILED` when it did not (the plan is printed either way)."""
    return 0 if result.converged else EXIT_FAILED


def _print_parts(result: PlanResult) -> None:
    """The plan's parts and its final state, for ``plan``. A minimum-time motion lists its own
    parts (launch, cruise, landing); a refined plan the steering parts it was refined from.
    Angles are printed in the goal's branch (a plan reaches the goal modulo 2π), saying so."""
    ref = result.refinement
    refined = ref is not None and ref.plan is result.plan
    optimal = result.method == "optimal"
    if refined and ref is not None:
        print(f"plan       1 refined segment ({ref.objective}) of {result.duration:.2f} s, "
              "refined from the steering plan:")  # fmt: skip
    elif optimal and result.parts:
        n = len(result.parts)
        print(f"plan       minimum-time motion of {result.duration:.2f} s in {n} parts:")
    elif optimal:  # start == goal within tol: an empty plan
        print("plan       none: the start is the goal within tol")
    shift = branch_shift(result.final_state, result.goal)

    def state(values: Sequence[float]) -> str:
        return ", ".join(f"{v:+.6f}" for v in np.asarray(values) + shift)

    for part in result.parts:
        its = " " * 14 if optimal else f"{part.iterations:>3} iterations"
        print(f"  {'steering ' if refined else ''}{part.name:<14} {its}  {part.duration:8.2f} s  "
              f"end ({state(part.end_state)})")  # fmt: skip
    print(f"final      ({state(result.final_state)})")
    if shift.any():
        own = []
        for j in np.flatnonzero(shift):
            raw, k = result.final_state[j], -round(shift[j] / (2 * np.pi))
            turns = f"{'+' if k > 0 else '−'} {'' if abs(k) == 1 else abs(k)}2π"
            own.append(f"{STATE_SYMBOLS[j]} = {raw:+.6f} = {raw - 2 * np.pi * k:+.6f} {turns}")
        print(f"angles     printed in the goal's branch: the plan ends at {', '.join(own)} (it "
              "reaches the goal modulo 2π; --json gives its own values)")  # fmt: skip


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .planning.controllability import analyze

    for name in ("k", "R"):  # the ranges plan applies ([robot] k, R)
        if (v := getattr(args, name)) is not None:
            try:
                option_named(RobotSettings, name).check(v)
            except ParameterError as e:
                raise UsageError(f"--{e}") from None
    params = RobotParams(R=args.R if args.R is not None else 1.0,
                         k=args.k if args.k is not None else 2.5, c=1.0)  # fmt: skip
    rep = analyze(args.state, params)
    if args.json:
        print(json_text(rep.to_dict(), indent=None), end="")
        return 0
    print(f"state               {rep.state}")
    print(f"on singular line    {rep.on_singular_line}")
    print(f"rank g1..g5         {rep.rank_g12345}")
    print(f"rank with [g1,g4]   {rep.rank_with_h6}")
    print(f"growth vector       {rep.growth_vector}")
    print(f"degree of nonholonomy {rep.degree_of_nonholonomy}")
    print(f"controllable        {rep.controllable}")
    return 0


#: The subcommands and their one-line help, in the order ``--help`` lists them.
COMMANDS = {
    "plan": "plan a state-to-state motion on the reduced model",
    "analyze": "controllability analysis (Lie algebra rank) at a state",
    "validate": "plan, play in MuJoCo and check every scenario",
    "play": "plan, play in MuJoCo, check, and write data, recording and video",
    "view": "open an existing run folder (or .rrd) in the Rerun viewer, running nothing",
    "campaign": "a Monte Carlo campaign of scenarios on Dask (Parquet)",
    "demo": "the paper's example beside the minimum-time motion, both played and checked",
}


#: The subcommands that plan (and read ``SPHERE_ROTORS_PLAN_WORKERS``).
PLANNING_COMMANDS = frozenset({"plan", "validate", "play", "campaign"})


def _add_plan(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", help="scenario file or shipped scenario name")
    p.add_argument("--start", type=state_arg, help="start state ϑ,ϕ,ψ,x,y (e.g. 0,0,3*pi/4,2,2)")
    p.add_argument("--goal", type=state_arg, help="goal state ϑ,ϕ,ψ,x,y")
    _add_scenario_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--export", type=export_arg, metavar="FILE",
                   help="also write the plan's exact controls (plan_exact.json, docs/replay.md)")  # fmt: skip
    p.set_defaults(func=_cmd_plan)


def export_arg(text: str) -> Path:
    """``plan --export FILE``: a path that is not a folder (checked before the planning)."""
    path = path_arg(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder: give the file to write")
    return path


def _add_analyze(p: argparse.ArgumentParser) -> None:
    p.add_argument("--state", type=state_arg, required=True, help="state ϑ,ϕ,ψ,x,y")
    p.add_argument("--k", type=float_arg, help="inertia ratio k (default 2.5)")
    p.add_argument("--R", type=float_arg, help="radius (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_analyze)


def _add_command(name: str, p: argparse.ArgumentParser) -> None:
    """The arguments of subcommand ``name`` (importing its module: Rerun for ``play``, the
    campaign engine for ``campaign``)."""
    if name == "plan":
        _add_plan(p)
        return
    if name == "analyze":
        _add_analyze(p)
        return
    if name == "validate":
        from .batch import validation as module
    elif name == "play":
        from .app import play as module
    elif name == "view":
        from .app import view as module
    elif name == "demo":
        from .app import demo as module  # type: ignore[no-redef]
    else:
        from .batch import campaign as module
    module.add_arguments(p)
    p.set_defaults(func=module.run)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand; with ``command``, only that one's arguments are built
    (the others are listed, their modules not imported: ``plan`` starts without Rerun; ``""``
    builds none, enough for ``--help``, ``--version`` and an unknown command's error)."""
    parser = argparse.ArgumentParser(
        prog="sphere-rotors",
        description="Motion planning for a spherical robot driven by two internal rotors "
        "(Morinaga, Svinin, Yamamoto, IEEE T-RO 2014), validated in MuJoCo.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, text in COMMANDS.items():
        p = sub.add_parser(name, help=text)
        if command is None or command == name:
            _add_command(name, p)
    return parser


def command_of(argv: Sequence[str]) -> str:
    """The subcommand ``argv`` names: its first word that is not an option (the top level has
    only ``-h`` and ``--version``, which take no value), or ``""`` when that is none of
    :data:`COMMANDS`."""
    word = next((a for a in argv if not a.startswith("-")), "")
    return word if word in COMMANDS else ""


def choose_gl_backend() -> None:
    """Headless rendering where the user has not chosen: ``MUJOCO_GL=egl`` on Linux without a
    display (MuJoCo reads it when it is first imported, so this runs before that)."""
    if "MUJOCO_GL" in os.environ or not sys.platform.startswith("linux"):
        return
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ["MUJOCO_GL"] = "egl"


#: Options whose value may start with a minus sign (``--start -pi/2,0,0,0,0``): argparse would
#: take such a value for an option, so it is joined to its option (``--start=-pi/2,...``).
VALUE_OPTIONS = frozenset({"--start", "--goal", "--state", "--k", "--R", "--time-scale",
                           "--timelapse", "--fps"}) | numeric_flags(RobotSettings, PlannerOptions,
                                                                    Faults, FeedbackOptions) \
    | numeric_flags(MotionOptions, prefix=OPTIMAL)  # fmt: skip
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.|\(|pi)")


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """``[..., "--tol", "-1e-3"]`` → ``[..., "--tol=-1e-3"]`` for :data:`VALUE_OPTIONS`, so that a
    negative value reaches its own parser (and a clear message) instead of argparse's
    "expected one argument"."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in VALUE_OPTIONS and i + 1 < len(argv) and _NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
        else:
            out.append(a)
            i += 1
    return out


@contextlib.contextmanager
def deprecations_on_stderr() -> Iterator[None]:
    """A :class:`FutureWarning` (a scenario key in its old section, say) printed as a
    ``warning: ...`` line on stderr, without Python's file and line; other warnings as usual."""
    with warnings.catch_warnings():
        usual = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                 file: TextIO | None = None, line: str | None = None) -> None:  # fmt: skip
            if issubclass(category, FutureWarning):
                print(f"warning: {message}", file=sys.stderr)
            else:
                usual(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sphere-rotors``; returns the exit code.

    SIGINT and SIGTERM stop any subcommand from the first instruction on (parsing and the heavy
    imports included): exit 130 and "interrupted" on stderr, without a traceback, whatever the
    signal cut short (:mod:`sphere_rotors.interrupts`); staging folders are removed, viewers,
    workers and forked guesses stopped, and a campaign's finished rows written on the way out.
    """
    with stopping_on_signals(program=argv is None):
        try:
            code = _run(argv)
        except BaseException as e:
            code = _exit_code(e)
        if stop_requested():  # even if something on the way swallowed the KeyboardInterrupt
            code = EXIT_INTERRUPTED
        if code == EXIT_INTERRUPTED:
            with contextlib.suppress(OSError, ValueError):
                print("interrupted", file=sys.stderr, flush=True)
        return code


def _run(argv: Sequence[str] | None) -> int:
    """The subcommand ``argv`` names, run: its exit code."""
    choose_gl_backend()
    words = join_negative_values(sys.argv[1:] if argv is None else argv)
    args = build_parser(command_of(words)).parse_args(words)
    if args.command in PLANNING_COMMANDS:
        from .planning.optimal.speculation import plan_workers

        plan_workers()  # a bad SPHERE_ROTORS_PLAN_WORKERS is bad input, whatever the method
    with deprecations_on_stderr():
        code = int(args.func(args) or 0)
    sys.stdout.flush()  # a closed pipe is found here, not in the interpreter's exit
    return code


def _exit_code(e: BaseException) -> int:
    """The exit code of a command that raised ``e`` (printing its error), or ``e`` raised again
    (a bug: its traceback; ``SystemExit``: argparse's own exit)."""
    # The viewer module is light; the model builder's ModelError is a ValueError, caught as one
    # without importing MuJoCo here.
    from .app.viewer import ViewerError

    if isinstance(e, KeyboardInterrupt) or stop_requested():
        # Anything raised while a signal unwinds the run (an import cut short and tried again
        # by a clean-up, say) is the signal's doing, not a failure of its own.
        return EXIT_INTERRUPTED
    if isinstance(e, (ParameterError, ScenarioError, UsageError, ViewerError, ValueError,
                      MissingExtraError)):  # fmt: skip
        print(f"error: {printable(e, lines=True)}", file=sys.stderr)  # names from files too
        return EXIT_BAD_INPUT
    if isinstance(e, BrokenPipeError):
        _drop_stdout()
        return EXIT_BROKEN_PIPE
    if isinstance(e, OSError):  # the disk is full, a device failed: no traceback
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {printable(where)}{e.strerror or e}", file=sys.stderr)
        return EXIT_FAILED
    raise e


#: Exit codes besides 0 and :data:`EXIT_BAD_INPUT` (see the module docstring).
EXIT_FAILED = 1
EXIT_BROKEN_PIPE = 141


def _drop_stdout() -> None:
    """After a broken pipe: point standard output at /dev/null, so that the interpreter's final
    flush does not fail again (with an "Exception ignored" message)."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
