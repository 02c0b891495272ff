"""Options declared once: every field of an options dataclass carries its type, default, range,
unit, help and choices, and everything else is read from there.

An options class is a frozen dataclass deriving from :class:`Options` whose fields are declared
with :func:`option` (or :func:`inherit`, which reuses another class's declaration)::

    @dataclass(frozen=True)
    class SteeringOptions(Options):
        eta: float = option(0.6, gt=0, le=1, help="step ratio η of the sub-goal")

Constructing an instance validates every field against its declaration (:func:`check`): the
message names the option and the bound. The same declarations give the scenario file's table
(:func:`from_table`), the JSON echo (:func:`to_dict`), and, in the application and batch layers,
the command-line flags, the docs' option tables and the campaign's columns.

Bounds: ``ge``/``le`` make a closed *supported range* (values outside are not meaningful for this
robot or would make a run unbounded); ``gt``/``lt`` make an open end of a mathematical domain
(η ∈ (0, 1], a circle radius below π/4). The two are worded differently in messages.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .params import ParameterError, check_finite

#: Key of the declaration in a dataclass field's metadata.
_KEY = "sphere_rotors.option"
KINDS = ("bool", "int", "str", "float", "vector")
#: Length of a ``vector`` option (a point or direction in 3-space, such as a body-frame offset).
VECTOR_SIZE = 3


def number_text(v: float) -> str:
    """A number in a message, unrounded: ``:g`` when that reads back as ``v`` (``4``,
    ``0.25``, ``1e+06``), else the shortest text that does (``repr``), so that 4.0000001 is
    never shown as "4" next to a bound of 4."""
    if isinstance(v, int | np.integer) and not isinstance(v, bool):
        return str(int(v))
    short = f"{float(v):g}"
    return short if float(short) == float(v) else repr(float(v))


@dataclass(frozen=True)
class Declaration:
    """What :func:`option` records for a field (its type and attribute come from the class)."""

    unit: str = ""
    help: str = ""
    choices: tuple[Any, ...] | None = None
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    name: str | None = None
    group: str = ""
    echo: bool = True


@dataclass(frozen=True)
class Option:
    """One option of an options class.

    Attributes
    ----------
    attr : str
        The dataclass attribute.
    name : str
        The option's name in scenario files, flags, columns and messages (usually ``attr``).
    kind : str
        ``bool``, ``int``, ``str``, ``float`` or ``vector`` (from the field's annotation; a
        vector, annotated ``tuple[float, float, float]``, is :data:`VECTOR_SIZE` numbers, each
        within the bounds).
    optional : bool
        ``None`` is allowed (the annotation includes ``None``).
    default : Any
    unit, help, group : str
        Unit of the value, one-line help, and the part of the algorithm that reads it (for
        instance ``"constant law"``).
    choices : tuple or None
        The allowed values of a ``str`` option.
    gt, ge, lt, le : float or None
        Bounds: ``ge``/``le`` closed, ``gt``/``lt`` open.
    echo : bool
        Part of the JSON echo of the options (:func:`to_dict`).
    """

    attr: str
    name: str
    kind: str
    optional: bool
    default: Any
    unit: str
    help: str
    group: str
    choices: tuple[Any, ...] | None
    gt: float | None
    ge: float | None
    lt: float | None
    le: float | None
    echo: bool

    @property
    def bounds(self) -> tuple[float, float]:
        """(lower, upper) bound, open or closed (−inf, inf where there is none)."""
        lo = self.gt if self.gt is not None else self.ge
        hi = self.lt if self.lt is not None else self.le
        return (-math.inf if lo is None else lo), (math.inf if hi is None else hi)

    @property
    def interval(self) -> str:
        """The bounds as text for tables and help: ``[0.01, 100]``, ``(0, 1]``, ``> 0``, ``≥ 2``
        (empty: none), six significant digits (π/4 is ``0.785398``)."""
        return self.interval_text(lambda v: f"{v:g}")

    def interval_text(self, number: Callable[[float], str] = number_text) -> str:
        """:attr:`interval` with ``number`` formatting the bounds (default: unrounded, as the
        range messages show them, :func:`number_text`)."""
        lo = self.gt if self.gt is not None else self.ge
        hi = self.lt if self.lt is not None else self.le
        if lo is None and hi is None:
            return ""
        if hi is None:
            assert lo is not None
            return f"{'>' if self.gt is not None else '≥'} {number(lo)}"
        if lo is None:
            return f"{'<' if self.lt is not None else '≤'} {number(hi)}"
        left = "(" if self.gt is not None else "["
        right = ")" if self.lt is not None else "]"
        return f"{left}{number(lo)}, {number(hi)}{right}"

    def check(self, value: Any) -> None:
        """Raise :class:`ParameterError` naming the option when ``value`` is not allowed."""
        if value is None and self.optional:
            return
        name = self.name
        if self.kind == "bool":
            if not isinstance(value, bool | np.bool_):
                raise ParameterError(f"{name} must be true or false, got {value!r}")
            return
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParameterError(f"{name} must be a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ParameterError(f"{name} must be one of {self.choices}, got {value!r}")
            return
        if self.kind == "vector":
            if (isinstance(value, str | bytes | Mapping) or not isinstance(value, Iterable)
                    or len(items := list(value)) != VECTOR_SIZE):  # fmt: skip
                raise ParameterError(f"{name} must be {VECTOR_SIZE} numbers (x, y, z), got "
                                     f"{value!r}")  # fmt: skip
            for i, x in enumerate(items):
                if isinstance(x, bool | np.bool_):
                    raise ParameterError(f"{name}[{i}] must be a number, got {x!r}")
                self._check_bounds(check_finite(f"{name}[{i}]", x), x)
            return
        if self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ParameterError(f"{name} must be an integer, got {value!r}")
            v = float(value) if abs(int(value)) < 2**1000 else math.copysign(math.inf, value)
        else:
            v = check_finite(name, value)
        self._check_bounds(v, value)

    def _check_bounds(self, v: float, value: Any) -> None:
        low_ok = (self.gt is None or v > self.gt) and (self.ge is None or v >= self.ge)
        high_ok = (self.lt is None or v < self.lt) and (self.le is None or v <= self.le)
        if low_ok and high_ok:
            return
        shown = number_text(value) if math.isfinite(v) else str(value)
        if self.gt is None and self.lt is None:  # a supported range
            if self.ge is not None and self.le is not None:
                raise ParameterError(
                    f"{self.name}: {shown} is outside the supported range {self.interval_text()}"
                )
            end = self.ge if self.ge is not None else self.le
            assert end is not None
            bound = f"{'at least' if self.ge is not None else 'at most'} {number_text(end)}"
            raise ParameterError(f"{self.name} must be {bound}, got {shown}")
        if self.gt == 0 and self.ge is None and self.lt is None and self.le is None:
            raise ParameterError(f"{self.name} must be positive, got {shown}")
        raise ParameterError(f"{self.name} must be in {self.interval_text()}, got {shown}")


def option(
    default: Any,
    *,
    unit: str = "",
    help: str = "",
    group: str = "",
    choices: tuple[Any, ...] | None = None,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    name: str | None = None,
    echo: bool = True,
) -> Any:
    """A dataclass field declaring one option (see :class:`Option` for the arguments)."""
    decl = Declaration(unit=unit, help=help, choices=None if choices is None else tuple(choices),
                       gt=gt, ge=ge, lt=lt, le=le, name=name, group=group, echo=echo)  # fmt: skip
    return field(default=default, metadata={_KEY: decl})


def inherit(cls: type, attr: str, **changes: Any) -> Any:
    """A field with the declaration (and default) of ``cls``'s option ``attr``, with ``changes``
    (``default=...``, ``help=...``, ...): one declaration serves two classes."""
    f = next(f for f in fields(cls) if f.name == attr)
    decl = f.metadata[_KEY]
    default = changes.pop("default", f.default)
    return field(default=default, metadata={_KEY: dataclasses.replace(decl, **changes)})


def _kind(annotation: Any) -> tuple[str, bool]:
    """(kind, optional) of a field annotation such as ``"float | None"``."""
    text = str(annotation)
    if "tuple" in text:
        return "vector", "None" in text
    kind = next(k for k in KINDS if k in text)
    return kind, "None" in text


@functools.cache
def options_of(cls: type) -> tuple[Option, ...]:
    """The options of an options class, in field order."""
    out = []
    for f in fields(cls):
        decl = f.metadata.get(_KEY)
        if decl is None:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with option()")
        kind, optional = _kind(f.type)
        out.append(Option(
            attr=f.name, name=decl.name or f.name, kind=kind, optional=optional,
            default=f.default, unit=decl.unit, help=decl.help, group=decl.group,
            choices=decl.choices, gt=decl.gt, ge=decl.ge, lt=decl.lt, le=decl.le,
            echo=decl.echo,
        ))  # fmt: skip
    return tuple(out)


def option_named(cls: type, name: str) -> Option:
    """The option of ``cls`` called ``name`` (its file/flag name)."""
    for o in options_of(cls):
        if o.name == name:
            return o
    raise KeyError(f"{cls.__name__} has no option {name!r}")


def check(instance: Any) -> None:
    """Validate every field of an options instance against its declaration."""
    cls: type = type(instance)
    for o in options_of(cls):
        o.check(getattr(instance, o.attr))


def to_dict(instance: Any, *, echo_only: bool = False) -> dict[str, Any]:
    """``{name: value}`` of an options instance (with ``echo_only``, the options whose
    declaration has ``echo=True``)."""
    cls: type = type(instance)
    return {o.name: getattr(instance, o.attr) for o in options_of(cls)
            if o.echo or not echo_only}  # fmt: skip


def nearest_key(key: str, allowed: Iterable[str]) -> str | None:
    """The allowed key ``key`` was most likely meant to be: one it starts with (``tolerance`` for
    ``tol``, which a similarity ratio of 0.5 would not find), else the closest by
    :func:`difflib.get_close_matches`; None when none is close."""
    names = list(allowed)
    prefixes = [a for a in names if len(a) >= 3 and key.lower().startswith(a.lower())]
    if prefixes:
        return max(prefixes, key=len)
    close = difflib.get_close_matches(key, names, n=1)
    return close[0] if close else None


def unknown_keys(given: Iterable[str], allowed: Iterable[str]) -> str | None:
    """The message for the keys of ``given`` that are not in ``allowed`` (each with the nearest
    allowed key, :func:`nearest_key`, and then the allowed ones), or None when there are none.

    The one wording of an unknown key in a scenario file, a campaign spec or an options table.

    >>> unknown_keys(["tolerance"], ["eta", "tol"])
    "unknown key(s) tolerance (did you mean 'tol'?); allowed: eta, tol"
    """
    names = list(allowed)
    unknown = sorted(set(given) - set(names))
    if not unknown:
        return None

    def one(key: str) -> str:
        near = nearest_key(key, names)
        return key if near is None else f"{key} (did you mean {near!r}?)"

    return f"unknown key(s) {', '.join(map(one, unknown))}; allowed: {', '.join(names)}"


def from_table(cls: type, table: Mapping[str, Any], *, number: Callable[[Any, str], float]) -> Any:
    """An options instance from a table of ``{name: value}`` (a scenario file's section).

    Values must have their option's kind: ``true``/``false``, an integer, a string, a number
    (converted by ``number(value, name)``, which may accept expressions), or a list of
    :data:`VECTOR_SIZE` numbers for a vector. Unknown names, values of
    the wrong kind and values outside their range raise :class:`ParameterError` naming the
    option.
    """
    known = {o.name: o for o in options_of(cls)}
    unknown = unknown_keys(table, known)
    if unknown:
        raise ParameterError(unknown)
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        o = known[key]
        if o.kind == "bool":
            if not isinstance(value, bool):
                raise ParameterError(f"{key}: expected true or false, got {value!r}")
        elif o.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f"{key}: expected an integer, got {value!r}")
        elif o.kind == "str":
            if not isinstance(value, str):
                raise ParameterError(f"{key}: expected a string, got {value!r}")
        elif o.kind == "vector":
            if not isinstance(value, list) or len(value) != VECTOR_SIZE:
                raise ParameterError(f"{key}: expected a list of {VECTOR_SIZE} numbers "
                                     f"[x, y, z], got {value!r}")  # fmt: skip
            value = tuple(number(v, f"{key}[{i}]") for i, v in enumerate(value))
        else:
            value = number(value, key)
        kwargs[o.attr] = value
    return cls(**kwargs)


def subset(source: Any, target: type, **changes: Any) -> Any:
    """An instance of ``target`` from the same-named options of ``source`` (an instance of a
    class that has them all, such as a subclass), with ``changes``."""
    values = {o.attr: getattr(source, o.attr) for o in options_of(target)}
    return target(**(values | changes))


@dataclass(frozen=True)
class Options:
    """Base of the options classes: construction validates every declared field, then the
    class's own cross-field rule (:meth:`check_combination`)."""

    def __post_init__(self) -> None:
        check(self)
        cls: type = type(self)
        for o in options_of(cls):  # a vector given as any sequence is kept as a tuple
            if o.kind == "vector" and (v := getattr(self, o.attr)) is not None:
                object.__setattr__(self, o.attr, tuple(float(x) for x in v))
        self.check_combination()

    def check_combination(self) -> None:
        """Rules that involve several options (none by default)."""
