"""The reports of the checks of one MuJoCo run (:mod:`sphere_rotors.simulation.checks`): the
per-sample measures, the gates' and the checks' report, each figure declared once with its unit
and help
(:mod:`sphere_rotors.planning.results`), from which their plain data, the campaign's units and the
run report's labels are read.

MuJoCo-free on purpose: the batch layer reads the declarations without importing the simulator.
Per-coordinate tuples are in the order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from ..planning.results import Figure, figure_of, figures_dict
from .settings import SimulationSettings

#: Units of the per-coordinate errors and their bars: radians, and radii for x, y.
_RAD_R = "rad, R"


@dataclass(frozen=True)
class RealisabilitySeries:
    """Per-sample realisability measures (c)-(e) and the error to plan (a) of one run.

    Attributes
    ----------
    t : (N,)
        Trace times [s].
    error_to_plan : (N, 5)
        |MuJoCo − plan| per coordinate (ϑ, ψ modulo 2π).
    slip_speed : (N,)
        Horizontal speed of the contact point [m/s].
    momentum_t, momentum_drift : (M,)
        Subsample times and |L_p(t) − L_p(0)| / ``momentum_scale``; on an unbalanced plant less
        the impulse of the gravity model's torque (``CheckReport.momentum_model``).
    momentum_scale : float
        Largest rotor momentum |Jr (q̇1 n1 + q̇2 n2)| of the run [kg m²/s].
    residual_t, residual : (K,)
        |n3 · Jω| / |Jω| where |Jω| is above ``RESIDUAL_FLOOR`` of its maximum; on an unbalanced
        plant |n3 · (I_P ω + Jr h − L(t))| / |I_P ω|, L(t) the gravity model's (``momentum_model``).
    """

    t: NDArray[np.float64]
    error_to_plan: NDArray[np.float64]
    slip_speed: NDArray[np.float64]
    momentum_t: NDArray[np.float64]
    momentum_drift: NDArray[np.float64]
    momentum_scale: float
    residual_t: NDArray[np.float64]
    residual: NDArray[np.float64]

    def measures(self) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """``{name: (t, values)}`` for the recording: error to plan (largest coordinate), slip
        speed, realisability residual and, when there was rotor momentum, its drift."""
        out = {
            "error_to_plan": (self.t, self.error_to_plan.max(axis=1)),
            "slip_speed": (self.t, self.slip_speed),
            "realisability_residual": (self.residual_t, self.residual),
        }
        if self.momentum_scale > 0:
            out["momentum_drift"] = (self.momentum_t, self.momentum_drift)
        return out


@dataclass(frozen=True)
class GateReport:
    """The gates of one run.

    Attributes
    ----------
    passed : bool
    reasons : tuple of str
        Which gate failed, where and by how much.
    max_error : tuple
        Largest |MuJoCo − plan| per coordinate over the whole run.
    slip_max : float
        Largest slip speed [m/s].
    friction_demand_max, friction_demand_t : float
        Largest measured friction demand (horizontal / normal contact force) and when [s].
    mu : float
        The shell-floor friction coefficient.
    run_tolerance, slip_tolerance, friction_gate : float
        The bounds.
    force_gate, actuator_force_max : float
        The actuator gate and the largest measured |actuator force| / forcerange.
    brief : tuple of str
        The failed gates, one line each.
    drifted : int
        How many coordinates left ``run_tolerance`` (the first ``drifted`` reasons).
    correction_gate, correction_max : float
        The bound on a tracked run's LQR correction and its largest |δq| [rad/s] (NaN: an
        open-loop run, nothing corrected).
    """

    passed: bool
    reasons: tuple[str, ...]
    max_error: tuple[float, ...]
    slip_max: float
    friction_demand_max: float
    friction_demand_t: float
    mu: float
    run_tolerance: float
    slip_tolerance: float
    friction_gate: float
    force_gate: float = SimulationSettings.force_gate
    actuator_force_max: float = math.nan
    brief: tuple[str, ...] = ()
    drifted: int = 0
    correction_gate: float = SimulationSettings.correction_gate
    correction_max: float = math.nan

    @property
    def only_drifted(self) -> bool:
        """The error to plan is the only gate that failed."""
        return self.drifted > 0 and len(self.reasons) == self.drifted

    #: The figures of the gates (the closed loop's and the checks' reports read them).
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("passed", help="every gate passed"),
        Figure("reasons", help="which gate failed, where and by how much"),
        Figure("max_error", _RAD_R, "largest |MuJoCo − plan| per coordinate over the run",
               in_summary=True),
        Figure("slip_max", "m/s", "slip speed of the contact point, max", in_summary=True),
        Figure("friction_demand_max", "1 (horizontal/normal force)",
               "friction demand measured in MuJoCo, max", in_summary=True),
        Figure("mu", "1", "friction coefficient μ of the shell-floor contact", in_summary=True),
        Figure("run_tolerance", _RAD_R, "bar of the error to plan at every sample"),
        Figure("slip_tolerance", "m/s", "bar of the slip speed"),
        Figure("friction_gate", "1 (of μ)", "bar of the friction demand"),
        Figure("force_gate", "1 (of the actuator forcerange)", "bar of the actuator force"),
        Figure("actuator_force_max", "1 (of the actuator forcerange)",
               "rotor actuator force measured in MuJoCo, max"),
        Figure("correction_gate", "rad/s", "bar of a tracked run's LQR correction"),
        Figure("correction_max", "rad/s", "LQR rotor-speed correction of a tracked run, max",
               in_summary=True),
    )  # fmt: skip


@dataclass(frozen=True)
class CheckReport:
    """Checks of one run. Per-coordinate tuples are in the order (ϑ, ϕ, ψ, x, y).

    Attributes
    ----------
    passed : bool
        Playback ok, every ``final_error`` ≤ ``tolerance``, every ``fidelity_error`` ≤
        ``fidelity_tolerance``, and the gates of :func:`gate_run` (error to plan over the whole
        run, slip, friction demand measured in MuJoCo) passed.
    reasons : tuple of str
        Why not (empty when passed), per check and coordinate.
    final_error : tuple
        |MuJoCo − plan| at the end (a); the largest over the run is the gates' ``max_error``.
    fidelity_error : tuple
        Largest |MuJoCo − reduced model driven by MuJoCo's rotor angle increments| (b).
    fidelity_model : str or None
        The model (b) compared against when not the driftless one: on a plant with a
        centre-of-mass offset, ``"gravity model, offset (dx, dy, dz) m"`` (the plant's true one).
    slip_rms : float
        Rms horizontal speed of the shell's contact point [m/s] (c); the largest is the gates'.
    momentum_drift : float
        Largest |L_p(t) − L_p(0)| of the angular momentum about the contact point, over
        ``momentum_scale`` (d); on an unbalanced plant less the impulse ∫ L̇ dt of the gravity
        model's torque on MuJoCo's states (``momentum_model``).
    momentum_model : str or None
        The model of that torque when the momentum is not conserved (None: a balanced plant), as
        ``fidelity_model``.
    momentum_scale : float
        Largest rotor momentum |Jr (q̇1 n1 + q̇2 n2)| of the run [kg m²/s].
    realisability_residual : float
        Largest |n3 · Jω| / |Jω| (e), where |Jω| is above 1 % of its maximum; on an unbalanced
        plant the n3 part of the gravity model's momentum less its L(0) + ∫ L̇ dt, over |I_P ω|.
    tolerance, fidelity_tolerance : float
        The bars of (a) at the end and of (b) over the run.
    gates : GateReport
        The gates (:func:`gate_run`): error to plan at every sample, slip, measured friction
        demand (f), measured actuator force (g), with their bounds; their figures are among this
        report's (:data:`FIGURES`: ``max_error``, ``slip_max``, ``gates_passed``, ...).
    series : RealisabilitySeries or None
        The per-sample measures behind the figures (None for a run without samples); not part of
        :meth:`to_dict`.
    brief : tuple of str
        The failed checks, one line each (the worst coordinate, the earliest time): the symptoms
        of a failed run in short.
    drift_only : bool
        The run failed on its error to plan alone (clean playback, fidelity, slip, friction,
        force and correction within their bars): it drifted off a plan MuJoCo realises.
    """

    passed: bool
    reasons: tuple[str, ...]
    final_error: tuple[float, ...]
    fidelity_error: tuple[float, ...]
    slip_rms: float
    momentum_drift: float
    momentum_scale: float
    realisability_residual: float
    tolerance: float
    fidelity_tolerance: float
    gates: GateReport
    series: RealisabilitySeries | None = field(default=None, repr=False, compare=False)
    brief: tuple[str, ...] = ()
    drift_only: bool = False
    fidelity_model: str | None = None
    momentum_model: str | None = None

    @property
    def max_final_error(self) -> float:
        return max(self.final_error)

    @property
    def max_fidelity_error(self) -> float:
        return max(self.fidelity_error)

    #: The figures of the report, the gates' among them (read through ``gates``).
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("passed", help="the run passed every check and gate"),
        Figure("reasons", help="why not, per check and coordinate"),
        Figure("symptoms", help="the failed checks, one line each", source="brief"),
        Figure("final_error", _RAD_R, "|MuJoCo − plan| per coordinate at the end",
               in_summary=True),
        figure_of(GateReport, "max_error", source="gates.max_error"),
        Figure("fidelity_error", _RAD_R, "largest |MuJoCo − reduced model driven by MuJoCo's "
               "rotor increments| per coordinate", in_summary=True),
        Figure("fidelity_model", help="the model of the fidelity error when not the driftless "
               "one (a plant with a centre-of-mass offset: the gravity model)", optional=True),
        figure_of(GateReport, "slip_max", source="gates.slip_max"),
        Figure("slip_rms", "m/s", "slip speed of the contact point, rms", in_summary=True),
        Figure("momentum_drift", "1 (relative)",
               "angular momentum drift about the contact point", in_summary=True),
        Figure("momentum_model", help="the model of the momentum's rate when not conserved (a "
               "plant with a centre-of-mass offset: the gravity model)", optional=True),
        Figure("momentum_scale", "kg m²/s", "momentum scale (largest rotor momentum)"),
        Figure("realisability_residual", "1", "realisability residual n3·Jω ⁄ ‖Jω‖, max",
               in_summary=True),
        Figure("tolerance", _RAD_R, "bar of the final error to plan"),
        Figure("fidelity_tolerance", _RAD_R, "bar of the model fidelity error"),
        *(figure_of(GateReport, k, source=f"gates.{k}") for k in (
            "run_tolerance", "slip_tolerance", "friction_gate", "mu", "friction_demand_max",
            "force_gate", "actuator_force_max", "correction_gate", "correction_max")),
        figure_of(GateReport, "passed", key="gates_passed", source="gates.passed"),
    )  # fmt: skip

    def to_dict(self) -> dict:
        """The figures as JSON-ready values (:data:`FIGURES`: tuples as lists; the series left
        out), the gates' among them."""
        return figures_dict(self)
