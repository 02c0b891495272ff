"""Checks of one MuJoCo run: plan vs MuJoCo, reduced model vs MuJoCo, slip, momentum, realisability,
and the gates a run must pass.

The reduced model of check (b) is the paper's driftless one, or, on a plant whose centre of mass
is off the sphere's centre, the gravity model (:mod:`~sphere_rotors.planning.gravity_model`) with
the plant's true offset: the driftless model is wrong there by construction (0.03 rad over 4 s at
1 mm, docs/guide/gravity.md), and check (b) judges the plant, not the model. Check (d), the
momentum drift, then subtracts the impulse of that model's torque: gravity changes the momentum;
check (e), the realisability residual, takes the n3 part of that model's momentum against it.

The measures they judge are taken in :mod:`sphere_rotors.simulation.measures` (MuJoCo's bodies and
contacts) and :mod:`sphere_rotors.planning.reduced_rollout` (the reduced model over MuJoCo's rotor
angles). The reports they give, :class:`~sphere_rotors.simulation.reports.CheckReport` and
:class:`~sphere_rotors.simulation.reports.GateReport`, are declared in
:mod:`sphere_rotors.simulation.reports` (MuJoCo-free) and exported here too.

State order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ are taken modulo 2π.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.gravity_model import GravityModel, measured_speeds, rollout, rollout_sampled
from ..planning.orientation import contact_angles_from_quaternion, matrix_from_quaternion
from ..planning.params import RobotParams
from ..planning.reduced_rollout import integrate_reduced
from ..planning.state import (
    STATE_SYMBOLS,
    error_scale,
    in_radii,
    unwrap_angles,
    wrapped_difference,
)
from .mass_offset import com_offset_of
from .measures import (
    MOMENTUM_SAMPLES,
    error_and_slip,
    measured_friction_demand,
    realisability_series,
)
from .playback import Playback
from .reports import CheckReport, GateReport, RealisabilitySeries
from .robot import SimRobot
from .settings import GateOptions
from .trace import Trace

#: A plant whose centre of mass lies within this fraction of R of the sphere's centre is
#: balanced: check (b) integrates the driftless model (the bar of ``measured_friction_demand``).
BALANCED = 1e-12


def check_run(
    playback: Playback,
    robot: SimRobot,
    gates: GateOptions | None = None,
    *,
    params: RobotParams | None = None,
    momentum_samples: int = MOMENTUM_SAMPLES,
) -> CheckReport:
    """Run checks (a)-(g) on a playback and its gates (:func:`gate_run`).

    Parameters
    ----------
    playback : Playback
    robot : SimRobot
        The robot that was simulated.
    gates : GateOptions, optional
        The bars: ``tolerance`` of (a) at the end of the run, ``fidelity_tolerance`` of (b) over
        the run, and those of :func:`gate_run` (default: the defaults; a scenario's are
        ``GateOptions.of(scenario.simulation)``).
    params : RobotParams, optional
        Reduced-model parameters for (b) and (e); by default the robot's own (``robot.params``).
        On a plant with a centre-of-mass offset, (b) is :func:`gravity_model_error` with these
        and the plant's offset (:func:`plant_model_error`), and (d) the momentum's change less
        the impulse of that model's torque (``realisability_series(gravity=)``), (e) the n3 part of
        that model's momentum less its prediction.
    """
    bars = GateOptions() if gates is None else gates
    tolerance, fidelity_tolerance = bars.tolerance, bars.fidelity_tolerance
    tr = playback.trace
    p = robot.params if params is None else params
    reasons: list[str] = []
    if not playback.ok:
        reasons.append(f"playback {playback.status.value}: {playback.message}")
    n = len(tr)
    if n < 2:
        nan5 = (math.nan,) * 5
        return CheckReport(
            passed=False, reasons=tuple(reasons or ["no samples"]),
            brief=tuple(reasons or ["no samples"]), final_error=nan5,
            fidelity_error=nan5, slip_rms=math.nan, momentum_drift=math.nan,
            momentum_scale=math.nan, realisability_residual=math.nan, tolerance=tolerance,
            fidelity_tolerance=fidelity_tolerance, gates=gate_run(playback, robot, bars),
        )  # fmt: skip

    # (b) and (d) on an unbalanced plant: the gravity model at its offset (None: balanced).
    plant = plant_gravity_model(robot, p)
    series = realisability_series(playback, robot, params=p, momentum_samples=momentum_samples,
                                  gravity=None if plant is None else plant[0])  # fmt: skip

    # (a) plan vs MuJoCo at the end (over the whole run: a gate).
    final_error = tuple(float(v) for v in series.error_to_plan[-1])

    # (b) reduced model driven by MuJoCo's rotor increments vs MuJoCo.
    fidelity_error, fidelity_model = _model_error(playback, robot, p, plant)

    drift = float(series.momentum_drift.max())
    scale = series.momentum_scale
    residual = float(series.residual.max()) if series.residual.size else 0.0

    names = STATE_SYMBOLS  # the tolerances are in radians and radii (state.error_scale)
    brief = list(reasons)
    failed = {}
    against = "" if fidelity_model is None else f" ({fidelity_model})"
    for key, label, errors, bar in (
        ("final", "final error to plan", final_error, tolerance),
        ("fidelity", f"model fidelity error{against}", fidelity_error, fidelity_tolerance),
    ):
        bad = [j for j, r in enumerate(in_radii(errors, p.R)) if not r <= bar]
        failed[key] = bool(bad)
        reasons += [f"{label} in {names[j]} {errors[j]:.3g} > {bar:g}" for j in bad]
        if bad:
            brief.append(f"{_worst(label, errors, bad)} > {bar:g}")
    gated = gate_run(playback, robot, bars, series=series)
    # Only the error to plan failed (at the end, during the run, or both): the run drifted off a
    # plan MuJoCo otherwise realises (a long straight roll is neutrally unstable).
    drift_only = (playback.ok and not failed["fidelity"]
                  and (gated.only_drifted or (gated.passed and failed["final"])))  # fmt: skip
    reasons.extend(gated.reasons)
    brief.extend(gated.brief)
    return CheckReport(
        passed=not reasons, reasons=tuple(reasons), brief=tuple(brief), final_error=final_error,
        fidelity_error=fidelity_error, slip_rms=float(np.sqrt(np.mean(series.slip_speed**2))),
        momentum_drift=drift, momentum_scale=scale, realisability_residual=residual,
        tolerance=tolerance, fidelity_tolerance=fidelity_tolerance, gates=gated, series=series,
        drift_only=drift_only, fidelity_model=fidelity_model, momentum_model=fidelity_model,
    )  # fmt: skip


def plant_gravity_model(
    robot: SimRobot, params: RobotParams | None = None
) -> tuple[GravityModel, str] | None:
    """The gravity model of an unbalanced plant and its name, or None for a balanced one (centre
    of mass within :data:`BALANCED` R of the centre): the model's parameters (by default the
    robot's own) at the plant's true offset, read from MuJoCo's bodies
    (:func:`~sphere_rotors.simulation.mass_offset.com_offset_of`)."""
    p = robot.params if params is None else params
    if robot.physical.com_offset <= BALANCED * robot.physical.R:
        return None
    model = GravityModel(p, tuple(com_offset_of(robot.model)), g=robot.gravity)
    text = ", ".join(f"{v:.3g}" if abs(v) > BALANCED * p.R else "0" for v in model.offset)
    return model, f"gravity model, offset ({text}) m"


def plant_model_error(
    playback: Playback, robot: SimRobot, params: RobotParams | None = None
) -> tuple[tuple[float, ...], str | None]:
    """Check (b) against the model that describes the plant: the largest |MuJoCo − model| per
    coordinate [rad, m], and which model (None: the driftless one).

    A balanced plant (centre of mass within :data:`BALANCED` R of the centre) is compared with
    the driftless model (:func:`reduced_model_error`); an unbalanced one with the gravity model
    at the plant's true offset, read from MuJoCo's bodies
    (:func:`~sphere_rotors.simulation.mass_offset.com_offset_of`, :func:`gravity_model_error`).
    ``params``: the models' parameters, by default the robot's own.
    """
    p = robot.params if params is None else params
    return _model_error(playback, robot, p, plant_gravity_model(robot, p))


def _model_error(
    playback: Playback, robot: SimRobot, p: RobotParams, plant: tuple[GravityModel, str] | None
) -> tuple[tuple[float, ...], str | None]:
    """Check (b) against the driftless model (``plant`` None) or the plant's gravity model."""
    if plant is None:
        return reduced_model_error(playback.trace, p), None
    return gravity_model_error(playback, robot, plant[0])[0], plant[1]


def gravity_model_error(
    playback: Playback, robot: SimRobot, model: GravityModel, *, L0: ArrayLike | None = None,
    rtol: float | None = None,
) -> tuple[tuple[float, ...], NDArray[np.float64]]:  # fmt: skip
    """Check (b) with the gravity model: the largest |MuJoCo − model| per coordinate over a run of
    at least two samples [rad, m], and the model's momentum about the contact point at every
    sample (N, 3) [kg m²/s].

    The model is driven by the rotor speeds MuJoCo recorded (the derivative of the cubic
    Hermite curve through its angles and speeds), from MuJoCo's first pose and, by default, the
    momentum ``L = I_P ω + Jr h`` of its first sample (``L0``: given). It is integrated by
    Runge-Kutta, one step per sample as the driftless check
    (:func:`~sphere_rotors.planning.gravity_model.rollout_sampled`), or with ``rtol`` by DOP853
    at that relative tolerance (:func:`~sphere_rotors.planning.gravity_model.rollout`, absolute
    1e-12; 6-10× the time).
    """
    tr = playback.trace
    if len(tr) < 2:
        raise ValueError("the gravity model's fidelity needs a run of at least two samples")
    t = np.asarray(tr.t, dtype=float)
    if L0 is None:
        rot0 = matrix_from_quaternion(tr.quat[0])
        v = robot.free_dof  # the free joint's angular velocity is in body axes
        L0 = model.momentum(rot0, rot0 @ playback.qvel[0, v + 3 : v + 6], tr.rotor_speed[0])
    if rtol is None:
        quats, xy, L = rollout_sampled(model, t, tr.rotor_angle, tr.rotor_speed, tr.quat[0],
                                       tr.pos[0, :2], L0)  # fmt: skip
    else:
        qdot = measured_speeds(t, tr.rotor_angle, tr.rotor_speed)
        quats, xy, L = rollout(model, qdot, t, tr.quat[0], tr.pos[0, :2], L0, rtol=rtol)
    ang = unwrap_angles(contact_angles_from_quaternion(quats), reference=tr.state[0])
    est = np.concatenate([ang, xy], axis=1)
    return tuple(float(e) for e in np.abs(wrapped_difference(tr.state, est)).max(axis=0)), L


def reduced_model_error(trace: Trace, params: RobotParams) -> tuple[float, ...]:
    """Check (b): the largest |MuJoCo − reduced model| per coordinate over a run of at least two
    samples, the model (momentum zero) driven by MuJoCo's rotor increments and speeds
    (:func:`~sphere_rotors.planning.reduced_rollout.integrate_reduced`) [rad, m]."""
    tr = trace
    dq = np.diff(tr.rotor_angle, axis=0)
    quats, xy = integrate_reduced(tr.quat[0], tr.pos[0, :2], dq, params, speeds=tr.rotor_speed,
                                  dt=np.diff(np.asarray(tr.t)))  # fmt: skip
    ang = unwrap_angles(contact_angles_from_quaternion(quats), reference=tr.state[0])
    red = np.concatenate([ang, xy], axis=1)
    return tuple(float(v) for v in np.abs(wrapped_difference(tr.state, red)).max(axis=0))


def _worst(label: str, errors: tuple[float, ...], bad: list[int]) -> str:
    """``"<label> <worst> in <coordinate>"``, with how many coordinates fail when several."""
    j = max(bad, key=lambda i: errors[i] if math.isfinite(errors[i]) else math.inf)
    more = f" (and {len(bad) - 1} more coordinates)" if len(bad) > 1 else ""
    return f"{label} {errors[j]:.3g} in {STATE_SYMBOLS[j]}{more}"


# ----------------------------------------------------------------------------------------------
# Gates: what a run must satisfy to pass, over the whole run.
#
# Momentum drift is not among them: the angular momentum about the contact point is conserved
# also while the shell slides (only the contact force acts there, and it passes through the
# contact point), so the drift checks MuJoCo's conservation law, not the rolling.


def gate_run(
    playback: Playback,
    robot: SimRobot,
    gates: GateOptions | None = None,
    *,
    series: RealisabilitySeries | None = None,
) -> GateReport:
    """A run passes only if, at every sample, the error to plan is within ``run_tolerance`` in
    every coordinate, the slip speed is below ``slip_tolerance`` [m/s], the friction demand
    measured in MuJoCo (:func:`measured_friction_demand`) is at most ``friction_gate · μ``, and
    the rotor actuators' force (MuJoCo's, every step: ``Playback.actuator_force``) is at most
    ``force_gate · forcerange`` (a saturated actuator does not apply what the plan needs). A
    tracked run (``Playback.correction``) also keeps its LQR correction within
    ``correction_gate`` [rad/s]: the feedback only takes out a drift, it does not make the
    plan. The bars are ``gates``' (:class:`~sphere_rotors.simulation.settings.GateOptions`,
    validated when made; default: the defaults); ``series``: the run's measures, if already
    computed (:func:`realisability_series`)."""
    bars = GateOptions() if gates is None else gates
    run_tolerance, slip_tolerance = bars.run_tolerance, bars.slip_tolerance
    friction_gate, force_gate = bars.friction_gate, bars.force_gate
    correction_gate = bars.correction_gate
    mu = robot.mu
    reasons: list[str] = []
    if len(playback.trace) < 2:
        nan5 = (math.nan,) * 5
        return GateReport(False, ("no samples",), nan5, math.nan, math.nan, math.nan, mu,
                          run_tolerance, slip_tolerance, friction_gate, force_gate,
                          brief=("no samples",), correction_gate=correction_gate)  # fmt: skip
    if series is None:  # the gates read (a) and (c) only: not the momentum nor the residual
        times = np.asarray(playback.trace.t)
        err, slip = error_and_slip(playback, robot)
    else:
        times, err, slip = series.t, series.error_to_plan, series.slip_speed
    max_error = tuple(float(v) for v in err.max(axis=0))
    scale = error_scale(robot.params.R)  # run_tolerance is in radians and radii
    first: list[float] = []
    for j, name in enumerate(STATE_SYMBOLS):
        if not max_error[j] <= run_tolerance * scale[j]:
            i = int(np.argmax(~(err[:, j] <= run_tolerance * scale[j])))
            first.append(float(times[i]))
            reasons.append(
                f"error to plan in {name} {max_error[j]:.3g} > run tolerance {run_tolerance:g}"
                f" during the run (first at t = {times[i]:.3f} s)"
            )
    bad = [j for j in range(5) if not max_error[j] <= run_tolerance * scale[j]]
    brief = []
    if bad:
        brief.append(f"{_worst('error to plan during the run', max_error, bad)} > "
                     f"{run_tolerance:g}, from t = {min(first):.3f} s")  # fmt: skip
    slip_max = float(slip.max())
    if not slip_max <= slip_tolerance:
        i = int(np.argmax(slip))
        reasons.append(
            f"slip {slip_max:.3g} m/s > {slip_tolerance:g} m/s (at t = {times[i]:.3f} s)"
        )
    t, ratio = measured_friction_demand(playback, robot)
    i = int(np.argmax(ratio))
    fmax, ft = float(ratio[i]), float(t[i])
    if not fmax <= friction_gate * mu:
        reasons.append(
            f"friction demand measured in MuJoCo {fmax:.3g} > {friction_gate:g} μ = "
            f"{friction_gate * mu:.3g} (at t = {ft:.3f} s)"
        )
    peak = playback.actuator_peak
    if not peak <= force_gate:
        pair, i = _force_peak(playback)
        reasons.append(
            f"rotor pair {pair} actuator force {peak:.3g} × forcerange > {force_gate:g} "
            f"(at t = {times[i]:.3f} s)"
        )
    correction = playback.correction
    cmax = math.nan
    if correction is not None:
        size = np.abs(correction).max(axis=1) if correction.size else np.zeros(1)
        i = int(np.argmax(size))
        cmax = float(size[i])
        if not cmax <= correction_gate:
            reasons.append(f"feedback correction {cmax:.3g} rad/s > {correction_gate:g} rad/s "
                           f"(at t = {times[i]:.3f} s)")  # fmt: skip
    brief += reasons[len(bad) :]  # slip, friction, force, correction: one line each already
    return GateReport(
        passed=not reasons, reasons=tuple(reasons), max_error=max_error, slip_max=slip_max,
        friction_demand_max=fmax, friction_demand_t=ft, mu=mu, run_tolerance=run_tolerance,
        slip_tolerance=slip_tolerance, friction_gate=friction_gate, force_gate=force_gate,
        actuator_force_max=peak, brief=tuple(brief), drifted=len(bad),
        correction_gate=correction_gate, correction_max=cmax,
    )  # fmt: skip


def _force_peak(playback: Playback) -> tuple[str, int]:
    """Pair (x or y) and sample of the largest actuator force."""
    i, j = np.unravel_index(int(np.argmax(np.abs(playback.actuator_force))),
                            playback.actuator_force.shape)  # fmt: skip
    return "xy"[int(j)], int(i)
