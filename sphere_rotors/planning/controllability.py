"""Controllability analysis of (7): Lie brackets, rank and growth vector at a state (Section II).

The brackets are computed symbolically (sympy, once per process) from the rotor-speed fields h1, h2
of (8), which stay regular on the singular line ϑ = ±π/2, where the fields g1, g2 of (12) do not.
Off the line the two sets span the same distribution (G = H T with T invertible), so the
distribution of g1, g2, g3 = [g1, g2], g4 = [g1, g3], g5 = [g2, g3] has the same rank as that of
the h's. Convention: [f, g] = (∂g/∂x) f − (∂f/∂x) g.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..extras import require
from .params import RobotParams
from .results import Figure, figures_dict
from .state import MAX_ANGLE, MAX_POSITION, STATE_SYMBOLS

#: Relative singular-value threshold for the numerical rank (of the equilibrated matrix).
RANK_TOL = 1e-9
#: Sweeps of the row/column equilibration before the rank (see :func:`numerical_rank`).
EQUILIBRATION_SWEEPS = 20
#: |cos ϑ| below this counts as "on the singular line".
SINGULAR_TOL = 1e-9

# Bracket words up to length 4 (a Hall basis of the free Lie algebra on two generators).
BRACKETS: dict[str, tuple[str, str] | None] = {
    "h1": None,
    "h2": None,
    "h3": ("h1", "h2"),
    "h4": ("h1", "h3"),
    "h5": ("h2", "h3"),
    "h6": ("h1", "h4"),
    "h7": ("h2", "h4"),
    "h8": ("h2", "h5"),
}
LENGTH = {"h1": 1, "h2": 1, "h3": 2, "h4": 3, "h5": 3, "h6": 4, "h7": 4, "h8": 4}


@functools.cache
def symbolic_brackets():
    """``(symbols, names, matrix)``: the symbols (ϑ, ϕ, ψ, x, y, k, R), the bracket names of
    :data:`BRACKETS` and the sympy matrix whose columns are h1 ... h8 (c = 1)."""
    require("symbolic", "the controllability analysis")
    import sympy as sp  # only the analysis needs sympy

    th, ph, ps, x, y, k, R = sp.symbols("theta phi psi x y k R", real=True)
    X = sp.Matrix([th, ph, ps, x, y])
    st, ct, sph, cph, sps, cps = (
        sp.sin(th),
        sp.cos(th),
        sp.sin(ph),
        sp.cos(ph),
        sp.sin(ps),
        sp.cos(ps),
    )
    n1x, n1y = ct * cps + st * sph * sps, -ct * sps + st * sph * cps
    n2x, n2y = cph * sps, cph * cps
    fields = {
        "h1": sp.Matrix([st * sph / cph, ct, st * (sph**2 + k * cph**2) / cph, -R * n1y, R * n1x]),
        "h2": sp.Matrix([1, 0, (1 - k) * sph, -R * n2y, R * n2x]),
    }
    for name, pair in BRACKETS.items():
        if pair is not None:
            f, g = fields[pair[0]], fields[pair[1]]
            fields[name] = g.jacobian(X) * f - f.jacobian(X) * g
    names = list(BRACKETS)
    return (th, ph, ps, x, y, k, R), names, sp.Matrix.hstack(*(fields[n] for n in names))


@functools.cache
def _bracket_functions():
    """The brackets as a numeric function of (sin, cos) of ϑ, ϕ, ψ, and k, R: on the singular
    line cos ϑ is then exactly 0 (cos of the double nearest π/2 is 6e-17, a direction that
    would count in the rank)."""
    require("symbolic", "the controllability analysis")
    import sympy as sp

    symbols, names, mat = symbolic_brackets()
    trig = sp.symbols("s_theta c_theta s_phi c_phi s_psi c_psi", real=True)
    subs = {}
    for angle, (sn, cn) in zip(symbols[:3], zip(trig[::2], trig[1::2], strict=True), strict=True):
        subs[sp.sin(angle)], subs[sp.cos(angle)] = sn, cn
    mat = mat.xreplace(subs)
    assert not mat.free_symbols & set(symbols[:3]), (
        "the brackets depend on the angles only via sin, cos"
    )
    return names, sp.lambdify((*trig, *symbols[3:]), mat, modules="numpy", cse=True)


def bracket_fields(state: ArrayLike, params: RobotParams) -> dict[str, NDArray[np.float64]]:
    """Values at ``state`` of h1, h2 (c = 1) and their brackets h3 ... h8 (see ``BRACKETS``)."""
    names, fn = _bracket_functions()
    s = np.asarray(state, dtype=float)
    trig = [f(a) for a in s[:3] for f in (math.sin, math.cos)]
    if abs(trig[1]) < SINGULAR_TOL:  # on the singular line: exactly on it
        trig[0], trig[1] = math.copysign(1.0, trig[0]), 0.0
    M = np.asarray(fn(*trig, s[3], s[4], params.k, params.R), dtype=float)
    return {n: M[:, i] for i, n in enumerate(names)}


def equilibrated(A: NDArray[np.float64], sweeps: int = EQUILIBRATION_SWEEPS) -> NDArray[np.float64]:
    """``D1 A D2`` with positive diagonal D1, D2 making every nonzero row and column of largest
    magnitude about 1 (Ruiz's iteration: divide rows and columns by the square roots of their
    largest entries). The rank is unchanged by such scalings."""
    B = np.array(A, dtype=float)
    for _ in range(sweeps):
        r = np.sqrt(np.abs(B).max(axis=1))
        c = np.sqrt(np.abs(B).max(axis=0))
        B = B / np.where(r > 0, r, 1.0)[:, None] / np.where(c > 0, c, 1.0)[None, :]
    return B


def numerical_rank(A: NDArray[np.float64]) -> int:
    """The rank of ``A``: singular values of the equilibrated matrix above :data:`RANK_TOL`
    times the largest.

    The entries of the brackets span many orders of magnitude (the x, y rows scale with R,
    the deeper brackets with powers of k: at k = 10⁴, R = 10³ they reach 10¹³ while the ϑ row
    stays near 1), so a threshold relative to the largest singular value of ``A`` itself takes
    true directions for zero (it gave a growth vector [2, 3, 3, 2]). After equilibration the
    smallest singular value that is not zero stays above 1e-7 over k ∈ [0, 10⁴],
    R ∈ [10⁻³, 10³], while a rank drop (the singular line) leaves ~1e-16; the tests compare
    with a 60-digit evaluation (mpmath).
    """
    if not np.all(np.isfinite(A)):
        raise ValueError("the Lie brackets are not finite at this state and robot")
    sv = np.linalg.svd(equilibrated(A), compute_uv=False)
    return int(np.sum(sv > RANK_TOL * sv[0])) if sv[0] > 0 else 0


def _rank(vectors: list[NDArray[np.float64]]) -> int:
    return numerical_rank(np.stack(vectors, axis=1))


@dataclass(frozen=True)
class ControllabilityReport:
    """Lie algebra rank condition at a state.

    Attributes
    ----------
    state : tuple
        (ϑ, ϕ, ψ, x, y).
    on_singular_line : bool
        ϑ = ±π/2 (contact point on the rotors' equator).
    rank_g12345 : int
        Rank of {h1, h2, h3, h4, h5} (that of g1 ... g5 off the singular line): 5 off the line.
    rank_with_h6 : int
        Rank of {h1, h2, h3, h4, h6}, h6 = [h1, h4]: 5 on the singular line too.
    growth_vector : tuple
        (n1, ..., nr), dimensions of the spans of brackets of length ≤ s.
    degree_of_nonholonomy : int
        r, the first s with n_s = 5 (3 off the line, 4 on it).
    controllable : bool
    """

    state: tuple[float, ...]
    on_singular_line: bool
    rank_g12345: int
    rank_with_h6: int
    growth_vector: tuple[int, ...]
    degree_of_nonholonomy: int
    controllable: bool

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("state", "rad, m", "the state analysed (ϑ, ϕ, ψ, x, y)"),
        Figure("on_singular_line", help="ϑ = ±π/2"),
        Figure("rank_g1_to_g5", help="rank of h1 ... h5", source="rank_g12345"),
        Figure("rank_with_h6", help="rank of h1 ... h4, h6 = [h1, h4]"),
        Figure("growth_vector", help="dimensions of the spans of brackets of length ≤ s"),
        Figure("degree_of_nonholonomy", help="the first s with n_s = 5"),
        Figure("controllable", help="the Lie algebra rank condition holds"),
    )

    def to_dict(self) -> dict:
        """JSON-ready summary (:data:`FIGURES`)."""
        return figures_dict(self)


def analyze(state: ArrayLike, params: RobotParams) -> ControllabilityReport:
    """Rank and growth vector of the distribution of (7) at ``state`` (Section II).

    The chart (ϑ, ϕ, ψ) itself is singular at ϕ = ±π/2; such states are rejected.
    """
    s = np.asarray(state, dtype=float)
    if s.shape != (5,) or not np.all(np.isfinite(s)):
        raise ValueError(f"state must be 5 finite numbers (ϑ, ϕ, ψ, x, y), got {state!r}")
    for label, v, bound, unit in zip(STATE_SYMBOLS, s, [MAX_ANGLE] * 3 + [MAX_POSITION] * 2,
                                     ["rad"] * 3 + ["m"] * 2, strict=True):  # fmt: skip
        if abs(v) > bound:  # the bounds of plan's start and goal (check_state)
            raise ValueError(f"state {label} = {v:g} is beyond ±{bound:g} {unit}")
    if abs(math.cos(s[1])) < SINGULAR_TOL:
        raise ValueError("ϕ = ±π/2 is a singularity of the contact-coordinate chart")
    f = bracket_fields(s, params)
    growth, span = [], []
    for length in range(1, 5):
        span += [f[n] for n in BRACKETS if LENGTH[n] == length]
        growth.append(_rank(span))
        if growth[-1] == 5:
            break
    r = len(growth) if growth[-1] == 5 else 0
    return ControllabilityReport(
        state=tuple(map(float, s)),
        on_singular_line=abs(math.cos(s[0])) < SINGULAR_TOL,
        rank_g12345=_rank([f[n] for n in ("h1", "h2", "h3", "h4", "h5")]),
        rank_with_h6=_rank([f[n] for n in ("h1", "h2", "h3", "h4", "h6")]),
        growth_vector=tuple(growth),
        degree_of_nonholonomy=r,
        controllable=growth[-1] == 5,
    )
