"""Command-line argument types shared by the subcommands, and the usage error they raise.

Every parser here is strict: it names the argument and the expected form, and returns finite
real numbers only.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from .scenario_files import ScenarioError, eval_expression

#: Exit code for bad input (the README's rule).
EXIT_BAD_INPUT = 2


class UsageError(ValueError):
    """Bad command-line input (exit code 2)."""


def state_arg(text: str) -> tuple[float, ...]:
    """Five comma-separated numbers or expressions of pi: ``ϑ,ϕ,ψ,x,y``."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 5 or any(not p for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected 5 comma-separated values ϑ,ϕ,ψ,x,y (none empty), got {text!r}"
        )
    try:
        return tuple(eval_expression(p, f"value {i + 1}") for i, p in enumerate(parts))
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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
                f"{v:g} is outside the supported range [{lo:g}, {hi:g}]"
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
