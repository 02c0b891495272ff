"""Results declared once: every figure a frozen result reports carries its key, unit and help, and
the result's plain data (``to_dict``), the campaign's unit table and the report's labels are read
from there.

A result class lists its figures, in the order its plain data has them, as a class attribute::

    @dataclass(frozen=True)
    class GateReport:
        slip_max: float
        ...
        FIGURES: ClassVar = (
            Figure("slip_max", unit="m/s", help="largest slip speed of the contact point"),
            ...
        )

        def to_dict(self) -> dict:
            return figures_dict(self)

A figure is read from the attribute of its name, or from ``source``: a dotted path through
nested results and properties (``"gates.slip_max"``), so a result can report the figures of the
results it holds without forwarding them one by one; :func:`figure_of` reuses another class's
declaration for such a figure (one declaration, two results). :func:`plain` makes the values
JSON-ready (tuples as lists, enumerations as their values).

The outcome shared by the results of a solver or a loop (status, message, final state, its error
per coordinate) is :class:`Outcome`.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .status import Status


@dataclass(frozen=True)
class Figure:
    """One figure of a result.

    Attributes
    ----------
    key : str
        Its name in the result's plain data (``to_dict``), the report and the campaign's row.
    unit : str
        Unit of the value (``"1"``: a ratio; empty: not a number).
    help : str
        What it is, in a few words (the report's label).
    source : str
        Where it is read on the result: a dotted path of attributes (default ``key``); a name
        ending in ``()`` is a method, called.
    clock : bool
        A wall-clock time (not reproducible: left out of a reproducible record).
    optional : bool
        Left out of the plain data when its value is None (a part only some runs have).
    in_summary : bool
        In a run's summary (``validate --json``, :func:`summary_keys`): its verdict and its
        measured figures, not the bars, reasons and large parts of the full record.
    """

    key: str
    unit: str = ""
    help: str = ""
    source: str = ""
    clock: bool = False
    optional: bool = False
    in_summary: bool = False

    def value(self, result: Any) -> Any:
        """The figure's value on ``result``, as it is there."""
        value = result
        for name in (self.source or self.key).split("."):
            if name.endswith("()"):
                value = getattr(value, name[:-2])()
            else:
                value = getattr(value, name)
        return value

    def read(self, result: Any) -> Any:
        """The figure's value on ``result``, as plain data (:func:`plain`)."""
        return plain(self.value(result))


def plain(value: Any) -> Any:
    """``value`` as JSON-ready data: a declared result as its figures (:func:`figures_dict`),
    tuples and arrays as lists (recursively), enumerations as their value, dicts copied;
    numbers, strings, booleans and None as they are."""
    if hasattr(type(value), "FIGURES"):
        return figures_dict(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def figures_of(cls: type) -> tuple[Figure, ...]:
    """The declared figures of a result class (its ``FIGURES``), in order."""
    return tuple(cls.FIGURES)  # type: ignore[attr-defined]


def figure_of(cls: type, name: str, **changes: Any) -> Figure:
    """The figure ``name`` of result class ``cls``, with ``changes`` (``key=...``, ``source=...``)."""
    for f in figures_of(cls):
        if f.key == name:
            return dataclasses.replace(f, **changes)
    raise KeyError(f"{cls.__name__} declares no figure {name!r}")


def figures_under(cls: type, path: str, *, skip: tuple[str, ...] = ()) -> tuple[Figure, ...]:
    """The figures of result class ``cls``, read through the attribute ``path`` of a result that
    holds one (``figures_under(CheckReport, "checks")``), without those named in ``skip``."""
    return tuple(dataclasses.replace(f, source=f"{path}.{f.source or f.key}")
                 for f in figures_of(cls) if f.key not in skip)  # fmt: skip


def figures_dict(
    result: Any, *, clock: bool = True, figures: tuple[Figure, ...] | None = None
) -> dict[str, Any]:
    """``{key: value}`` of every declared figure of ``result`` (or of ``figures``), in
    declaration order (``clock=False``: without the wall-clock times; an optional figure whose
    value is None is left out)."""
    out = {}
    for f in figures_of(type(result)) if figures is None else figures:
        if clock or not f.clock:
            value = f.read(result)
            if value is not None or not f.optional:
                out[f.key] = value
    return out


def summary_keys(cls: type) -> tuple[str, ...]:
    """The keys of the figures of ``cls`` in a run's summary (``in_summary=True``), in order."""
    return tuple(f.key for f in figures_of(cls) if f.in_summary)


def units_of(cls: type, prefix: str = "") -> dict[str, str]:
    """``{prefix + key: unit}`` of the figures of ``cls`` that have a unit."""
    return {prefix + f.key: f.unit for f in figures_of(cls) if f.unit}


@dataclass(frozen=True)
class Ended:
    """How a solver, a loop or one of their parts ended.

    Attributes
    ----------
    status : Status
        How it ended (:class:`~sphere_rotors.planning.status.Status`).
    message : str
        Why, in a sentence.
    """

    status: Status
    message: str

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED


@dataclass(frozen=True)
class Outcome(Ended):
    """What every solver or loop result says first: how it ended (:class:`Ended`: ``status``,
    ``message``) and where.

    Attributes
    ----------
    final_state : tuple
        The state it ended at (ϑ, ϕ, ψ, x, y).
    errors : tuple
        |final_state − goal| per coordinate (ϑ, ψ modulo 2π).
    """

    final_state: tuple[float, ...]
    errors: tuple[float, ...]

    #: The outcome's figures, for the results that report them (:func:`figure_of`).
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("status", help="how it ended"),
        Figure("converged", help="it ended converged"),
        Figure("message", help="why, in a sentence"),
        Figure("final_state", "rad, m", "the state it ended at"),
        Figure("errors", "rad, m", "|final state − goal| per coordinate"),
        Figure("final_error", "rad, m", "largest error per coordinate"),
    )

    @property
    def final_error(self) -> float:
        """The largest error per coordinate."""
        return float(max(self.errors))
