"""Command-line argument types shared by the subcommands, and the usage error they raise.

Every parser here is strict: it names the argument and the expected form, and returns finite
real numbers only.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..planning.schema import Option, number_text, options_of
from .scenario_files import ScenarioError, eval_expression

#: Exit codes (docs/guide/command-line.md): the work ran and its result failed (a run's checks, a
#: scenario of ``validate``), and bad input (nothing was run).
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class UsageError(ValueError):
    """Bad command-line input (exit code 2)."""


def _numbers_arg(text: str, names: str) -> tuple[float, ...]:
    """Comma-separated numbers or expressions of pi, one per name of ``names`` (``ϑ,ϕ,ψ,x,y``)."""
    parts = [p.strip() for p in text.split(",")]
    n = len(names.split(","))
    if len(parts) != n or any(not p for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected {n} comma-separated values {names} (none empty), got {text!r}"
        )
    try:
        return tuple(eval_expression(p, f"value {i + 1}") for i, p in enumerate(parts))
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def state_arg(text: str) -> tuple[float, ...]:
    """Five comma-separated numbers or expressions of pi: ``ϑ,ϕ,ψ,x,y``."""
    return _numbers_arg(text, "ϑ,ϕ,ψ,x,y")


def vector_arg(text: str) -> tuple[float, ...]:
    """A vector option's three comma-separated numbers: ``x,y,z``."""
    return _numbers_arg(text, "x,y,z")


def float_arg(text: str) -> float:
    """A number or an expression of pi."""
    try:
        return eval_expression(text, "value")
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def positive_arg(text: str) -> float:
    """A positive finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def bounded_arg(lo: float, hi: float) -> Callable[[str], float]:
    """A parser of a positive number within ``[lo, hi]`` (the message names the bound)."""

    def parse(text: str) -> float:
        v = positive_arg(text)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(
                f"{number_text(v)} is outside the supported range [{number_text(lo)}, "
                f"{number_text(hi)}]"
            )
        return v

    return parse


def path_arg(text: str) -> Path:
    """A path that is not empty (``--out ""`` would silently mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return Path(text)


def seconds_arg(hi: float) -> Callable[[str], float]:
    """A parser of a duration in ``[0, hi]`` seconds (0 allowed: "none")."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a number of seconds, got {text!r}"
            ) from None
        if not (math.isfinite(v) and 0 <= v <= hi):
            raise argparse.ArgumentTypeError(
                f"{text} is outside the supported range [0, {number_text(hi)}]"
            )
        return v

    return parse


def size_arg(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in even pixels within [16, 4096]."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT such as 640x480, got {text!r}"
        ) from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096) or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(
            f"size: even numbers of pixels in [16, 4096], got {text!r}"
        )
    return w, h


def port_arg(text: str) -> int:
    """A TCP port number."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port must be in 1..65535, got {port}")
    return port


# ----------------------------------------------------------------------------------------------
# Flags of the options classes, from their declarations


def option_flag(o: Option, prefix: str = "") -> str:
    """The flag of an option: ``--eta-law`` for ``eta_law`` (``--dT`` for ``dT``); with a
    ``prefix`` (a section's name, for a section whose names the others also use),
    ``--optimal-tol`` for ``tol``."""
    return "--" + (f"{prefix}_" if prefix else "").replace("_", "-") + o.name.replace("_", "-")


def _dest(o: Option, prefix: str) -> str:
    return f"{prefix}_{o.attr}" if prefix else o.attr


def option_help(o: Option) -> str:
    """The help line of an option: its group, help, unit, range and default."""
    facts = [f"[{o.unit}]" if o.unit else "", o.interval,
             f"default {'none' if o.default is None else o.default}"]  # fmt: skip
    head = f"{o.group}: {o.help}" if o.group else o.help
    return f"{head} ({'; '.join(f for f in facts if f)})"


def add_option_flags(group: Any, cls: type, *, prefix: str = "") -> None:
    """One flag per option of ``cls`` (an argparse parser or group): the kind gives the parser
    (numbers and expressions of pi, integers, choices, ``--x/--no-x``); the default is None, so
    that only what was given overrides the scenario. ``prefix``: see :func:`option_flag`."""
    for o in options_of(cls):
        kw: dict[str, Any] = {"dest": _dest(o, prefix), "default": None, "help": option_help(o)}
        if o.kind == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif o.kind == "str":
            kw["choices"] = o.choices
        elif o.kind == "vector":
            kw["type"], kw["metavar"] = vector_arg, "X,Y,Z"
        else:
            kw["type"] = int if o.kind == "int" else float_arg
        group.add_argument(option_flag(o, prefix), **kw)


def option_values(args: argparse.Namespace, cls: type, *, prefix: str = "") -> dict[str, Any]:
    """The options of ``cls`` given on the command line (attribute → value)."""
    return {o.attr: v for o in options_of(cls)
            if (v := getattr(args, _dest(o, prefix), None)) is not None}  # fmt: skip


def numeric_flags(*classes: type, prefix: str = "") -> frozenset[str]:
    """The flags of the numeric options of ``classes`` (their values may start with a minus)."""
    return frozenset(option_flag(o, prefix) for cls in classes for o in options_of(cls)
                     if o.kind in ("int", "float", "vector"))  # fmt: skip
