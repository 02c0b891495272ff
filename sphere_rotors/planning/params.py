"""Robot parameters of the reduced model: radius R, inertia ratio k (9) and rotor ratio c (10)."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The smallest inertia ratio a mass distribution inside a sphere of radius R can have: all the mass
#: on the surface (a thin shell), J = (2/3) M R^2, so k = 1 + M R^2 / J = 2.5.
THIN_SHELL_K = 2.5
#: Relative slack of the thin-shell bound for parameters taken about a soft contact point.
REALISABLE_SLACK = 1e-5


class ParameterError(ValueError):
    """A robot parameter, state or option is out of its domain; the message names it."""


def check_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {v}")
    return v


def check_positive(name: str, value: float) -> float:
    """``value`` as a positive finite float, or :class:`ParameterError` naming ``name``."""
    v = check_finite(name, value)
    if v <= 0:
        raise ParameterError(f"{name} must be positive, got {v}")
    return v


@dataclass(frozen=True)
class RobotParams:
    """Parameters of the reduced model (7)-(13).

    Attributes
    ----------
    R : float
        Radius of the spherical shell [m].
    k : float
        Inertia ratio ``Jxx / Jzz`` of (9). Physically ``k >= 2.5``; ``k = 0`` is the hypothetical
        kinematic (pure rolling) case of Section III-C, allowed for comparison only. Values in
        ``(0, 1]`` make (7) meaningless and are rejected.
    c : float
        Rotor ratio ``Jr / Jxx`` of (10). Only the rotor speeds depend on it; the planned path in
        the contact coordinates does not.
    M, Jzz, Jxx, Jr : float or None
        Physical quantities the ratios come from, when known: total mass, composite inertia about
        the centre with the rotors locked (isotropic), the same about a horizontal axis through the
        contact point (``Jzz + M R^2``), and the axial inertia of one rotor pair (the two rotors on
        an axis are driven in tandem, so their inertias add).
    source : str
        Where the numbers come from (``"paper"``, a model file, ...), for reports.
    """

    R: float = 1.0
    k: float = 2.5
    c: float = 0.1
    M: float | None = None
    Jzz: float | None = None
    Jxx: float | None = None
    Jr: float | None = None
    source: str = "given"

    def __post_init__(self) -> None:
        R = check_finite("R", self.R)
        k = check_finite("k", self.k)
        c = check_finite("c", self.c)
        if R <= 0.0:
            raise ParameterError(f"R must be positive, got {R}")
        if k < 0.0 or 0.0 < k <= 1.0:
            raise ParameterError(
                f"k must be 0 (hypothetical kinematic case) or greater than 1, got {k}"
            )
        if c <= 0.0:
            raise ParameterError(f"c must be positive, got {c}")
        for name in ("M", "Jzz", "Jxx", "Jr"):
            value = getattr(self, name)
            if value is not None and check_finite(name, value) <= 0.0:
                raise ParameterError(f"{name} must be positive, got {value}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "c", c)

    @classmethod
    def from_inertia(
        cls, *, R: float, M: float, Jzz: float, Jr: float, source: str = "inertia"
    ) -> RobotParams:
        """Build the ratios (9)-(10) from the physical quantities.

        .. math:: J_{xx} = J_{zz} + M R^2, \\quad k = J_{xx}/J_{zz}, \\quad c = J_r / J_{xx}
        """
        R = check_finite("R", R)
        M = check_finite("M", M)
        Jzz = check_finite("Jzz", Jzz)
        Jr = check_finite("Jr", Jr)
        if min(R, M, Jzz, Jr) <= 0.0:
            raise ParameterError("R, M, Jzz and Jr must all be positive")
        Jxx = Jzz + M * R * R
        return cls(R=R, k=Jxx / Jzz, c=Jr / Jxx, M=M, Jzz=Jzz, Jxx=Jxx, Jr=Jr, source=source)

    @property
    def kinematic(self) -> bool:
        """True for the hypothetical k = 0 case (kinematic pure rolling, Section III-C)."""
        return self.k == 0.0

    @property
    def physically_realisable(self) -> bool:
        """True when some mass distribution inside the sphere has this k (k >= 2.5).

        A simulator's soft contact rolls the shell on a lever slightly shorter than R, which
        lowers k about the contact point by ``(k - 1) pen / R``, pen being the penetration
        (4e-7 m on the shipped floor; 1.5 pen / R for a thin shell), so k down to
        2.5 (1 - 1e-5) still counts."""
        return self.k >= THIN_SHELL_K * (1.0 - REALISABLE_SLACK)

    @property
    def label(self) -> str:
        """Short description for reports: flags the hypothetical and thin-shell-limit cases."""
        if self.kinematic:
            return f"k = 0 (hypothetical kinematic pure rolling), R = {self.R:g}"
        note = "" if self.physically_realisable else " (not realisable: k < 2.5)"
        return f"k = {self.k:g}{note}, c = {self.c:g}, R = {self.R:g}"
