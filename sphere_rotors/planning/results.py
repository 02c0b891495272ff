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
from typing import Any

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
        Where it is read on the result: a dotted path of attributes (default ``key``).
    clock : bool
        A wall-clock time (not reproducible: left out of a reproducible record).
    """

    key: str
    unit: str = ""
    help: str = ""
    source: str = ""
    clock: bool = False

    def read(self, result: Any) -> Any:
        """The figure's value on ``result``, as plain data (:func:`plain`)."""
        value = result
        for name in (self.source or self.key).split("."):
            value = getattr(value, name)
        return plain(value)


def plain(value: Any) -> Any:
    """``value`` as JSON-ready data: tuples as lists (recursively), enumerations as their value,
    dicts copied; numbers, strings, booleans and None as they are."""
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


def figures_dict(result: Any, *, clock: bool = True) -> dict[str, Any]:
    """``{key: value}`` of every declared figure of ``result``, in declaration order
    (``clock=False``: without the wall-clock times)."""
    return {f.key: f.read(result) for f in figures_of(type(result)) if clock or not f.clock}


def units_of(cls: type, prefix: str = "") -> dict[str, str]:
    """``{prefix + key: unit}`` of the figures of ``cls`` that have a unit."""
    return {prefix + f.key: f.unit for f in figures_of(cls) if f.unit}


@dataclass(frozen=True)
class Outcome:
    """What every solver or loop result says first: how it ended and where.

    Attributes
    ----------
    status : Status
        How it ended (:class:`~sphere_rotors.planning.status.Status`).
    message : str
        Why, in a sentence.
    final_state : tuple
        The state it ended at (ϑ, ϕ, ψ, x, y).
    errors : tuple
        |final_state − goal| per coordinate (ϑ, ψ modulo 2π).
    """

    status: Status
    message: str
    final_state: tuple[float, ...]
    errors: tuple[float, ...]

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def final_error(self) -> float:
        """The largest error per coordinate."""
        return float(max(self.errors))
