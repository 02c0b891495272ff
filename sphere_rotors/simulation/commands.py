"""The commands of a playback: the plan sampled once on the playback's grid (:class:`PlanGrid`),
the rotor speed commands shaped for the ``intvelocity`` servos (:func:`shape_commands`, the
set-point lead of :func:`servo_preload` and :func:`servo_lead_ends`) and the servo model that
gives the actuator forces MuJoCo applies (:func:`actuator_forces`).

The rollout that sends these commands to MuJoCo and judges the run is
:mod:`sphere_rotors.simulation.playback`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..planning.model import angular_velocity
from ..planning.orientation import orientation_matrix
from ..planning.plan import Plan, PlanSample
from ..planning.timing.demand import LimitUse, limit_use
from ..planning.timing.uniform import demand_of
from .robot import SimRobot

#: Zero-command tail after the plan, so the servo lag dies out [s].
TAIL_TIME = 0.1


# ----------------------------------------------------------------------------------------------
# The plan on the playback's grid


@dataclass(frozen=True)
class PlanGrid:
    """The plan sampled once on the grid of a playback.

    Row ``k`` of ``sample`` is the plan at plan time ``t / time_scale`` (clipped to the plan's
    duration), ``k = 0 … 2 nstep``: even rows are the control steps ``t_i`` as MuJoCo's clock
    counts them (``time += dt`` from the start time: the trace's ``t``), odd rows the midpoints
    ``(i + 1/2) dt``, where the commands are taken (so the integrated command matches ∫q̇ to
    second order).

    Attributes
    ----------
    time_scale : float
        Real time / plan time.
    dt : float
        Control step [s].
    n_plan : int
        Steps of the plan proper; ``nstep`` adds the zero-command tail.
    nstep : int
    sample : PlanSample
        The plan's states, inputs and rotor speeds (for its own c) on the grid, plan time units.
    """

    time_scale: float
    dt: float
    n_plan: int
    nstep: int
    sample: PlanSample = field(repr=False)

    @classmethod
    def of(
        cls,
        plan: Plan,
        dt: float,
        time_scale: float,
        *,
        tail_time: float = TAIL_TIME,
        start_time: float = 0.0,
    ) -> PlanGrid:
        """Sample ``plan`` for a playback from MuJoCo time ``start_time``."""
        n_plan = math.ceil(plan.duration * time_scale / dt - 1e-9)
        nstep = n_plan + round(tail_time / dt)
        t = np.empty(2 * nstep + 1)
        # The steps exactly as MuJoCo's clock reaches them (a running sum), relative to the start.
        t[0::2] = np.cumsum(np.r_[start_time, np.full(nstep, dt)]) - start_time
        t[1::2] = (np.arange(nstep) + 0.5) * dt
        return cls(time_scale, dt, n_plan, nstep, plan.sample(t / time_scale))

    def commands(self) -> NDArray[np.float64]:
        """Rotor pair speeds per control step, (nstep, 2): the plan's q̇ at the midpoints divided
        by the time scale, zero in the tail."""
        cmd = np.zeros((self.nstep, 2))
        cmd[: self.n_plan] = self.sample.rotor_speeds[1 : 2 * self.n_plan : 2] / self.time_scale
        return cmd

    def shell_rates(self, robot: SimRobot) -> NDArray[np.float64]:
        """The shell's angular velocity along its body x and y axes at the midpoints (reduced
        model with the *robot's own* k and c on the planned path), zero in the tail; (nstep, 2)."""
        out = np.zeros((self.nstep, 2))
        if self.n_plan <= 0:
            return out
        mid = slice(1, 2 * self.n_plan, 2)
        state = self.sample.state[mid]
        rot = orientation_matrix(state[:, 0], state[:, 1], state[:, 2])
        w = angular_velocity(rot, self.sample.rotor_speeds[mid], robot.params)
        out[: self.n_plan] = np.einsum("nji,nj->ni", rot, w)[:, :2] / self.time_scale
        return out

    def at_steps(self, n: int) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
        """Planned state, segment and piece at the first ``n`` control steps."""
        rows = slice(0, 2 * n, 2)
        s = self.sample
        return s.state[rows], s.segment[rows].astype(np.intp), s.piece[rows].astype(np.intp)

    def limit_use(self, robot: SimRobot) -> tuple[LimitUse, ...]:
        """What the played commands ask of each of the robot's limits, at the step midpoints
        (:func:`~sphere_rotors.planning.timing.demand.limit_use`)."""
        if self.n_plan < 2:
            return ()
        mid = slice(1, 2 * self.n_plan, 2)
        s = self.sample
        t = (np.arange(self.n_plan, dtype=np.float64) + 0.5) * self.dt
        return limit_use(t, s.state[mid], s.rotor_speeds[mid] / self.time_scale,
                         robot.time_limits())  # fmt: skip

    def demand(self, plan: Plan, robot: SimRobot) -> dict:
        """What the played plan asks of the robot (see :func:`plan_demand`), from the grid."""
        if self.n_plan < 2:
            return demand_of(None, 1.0, plan, robot.time_limits(), 1.0)
        mid = slice(1, 2 * self.n_plan, 2)
        s = self.sample
        sub = PlanSample(s.t[mid], s.state[mid], s.inputs[mid], s.rotor_speeds[mid],
                         s.segment[mid], s.piece[mid])  # fmt: skip
        return demand_of(sub, self.dt / self.time_scale, plan, robot.time_limits(), self.time_scale)


# ----------------------------------------------------------------------------------------------
# Commands shaped for the servos, and the servo model


def _lead(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None,
    acceleration: bool,
) -> NDArray[np.float64]:
    """The set-point lead ``f = τ1 u + τ2 d/dt (u + ω_i)`` at the step starts t_n (nstep, 2).

    From the step midpoints' values: averages and central differences; at t_0 the speed is
    extrapolated and the derivative taken over the first step (the plan starts there, not at rest
    before it: its acceleration at t_0 is what the first step must already apply).
    """  # fmt: skip
    tau1, tau2 = robot.servo_lead
    zero = np.zeros((1, commands.shape[1]))
    u = np.vstack([zero, commands])  # u before the run is 0: it starts at rest
    lead = tau1 * 0.5 * (u[1:] + u[:-1])  # q̇ at the step starts t_n
    lead[0] = tau1 * (1.5 * commands[0] - 0.5 * commands[1])
    if acceleration:
        w = u if shell_rates is None else u + np.vstack([zero, shell_rates])
        rate = np.diff(w, axis=0) / robot.dt
        rate[0] = (w[2] - w[1]) / robot.dt
        lead = lead + tau2 * rate
    return lead


def shape_commands(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
    preload: bool = False,
    keep_end: bool = False,
) -> NDArray[np.float64]:
    """``ctrl`` that makes the ``intvelocity`` servos track the commanded rotor-angle path.

    A rotor pair obeys ``Jr (q̈ + ω̇_i) = F`` (``ω_i``: the shell's angular velocity along the
    pair axis) with the servo force ``F = kp (s − q) − kv q̇`` and the set-point ``s = ∫ctrl``.
    With ``ctrl = u`` the rotor angle lags ``∫u`` by about ``(kv u + Jr (u̇ + ω̇_i)) / kp``
    (0.23 rad at 50 rad/s). Feeding ``ctrl = u + ḟ`` with the lead
    ``f = τ1 u + τ2 d/dt (u + ω_i)``, ``τ1 = kv / kp``, ``τ2 = Jr / kp``, makes
    ``F = kp (∫u − q) + kv (u − q̇) + Jr (u̇ + ω̇_i)``: velocity and acceleration feed-forward
    within the one actuator, so its forcerange still bounds the whole pair torque. ``f`` is zero
    after the last step; at the first it is zero too (``∫ctrl = ∫u`` over the run: the final
    rotor angles are unchanged), unless ``preload``: then the set-point must start at the lead
    ``f(t_0)`` (:func:`servo_preload`, which
    :func:`~sphere_rotors.simulation.playback.play_plan` adds to the servo state ``act``), so the
    first step already applies the planned torque instead of building it up over the first steps
    (a transient that overshot the force margin, 0.954 of forcerange at step 0 against the 0.8
    planned, and the friction demand to 0.58 μ). ``velocity`` actuators get ``u`` unchanged.

    Parameters
    ----------
    commands : (nstep, 2)
        Pair speeds ``u`` held over each step (the plan's q̇ at the step midpoints).
    shell_rates : (nstep, 2), optional
        ``ω_i`` (body frame, x and y) at the same midpoints; None leaves out ``ω̇_i``.
    acceleration : bool
        False keeps only the velocity term ``τ1 u``.
    preload : bool
        Keep the lead at the first step (the set-point is pre-loaded with it).
    keep_end : bool
        Keep the lead after the last step (:func:`servo_lead_ends`): the servos go on at the
        last speed. Removing a lead ``τ1 u`` in one step is a force step ``kv u``: a rotor pair
        holding a push's momentum at 0.4 rad/s saturates its actuator for that step.
    """
    tau1, tau2 = robot.servo_lead
    if commands.shape[0] < 2 or (tau1 == 0.0 and tau2 == 0.0):
        return commands
    lead = _lead(robot, commands, shell_rates, acceleration)
    if not preload:
        lead[0] = 0.0
    end = lead[-1:] if keep_end else np.zeros((1, commands.shape[1]))
    return commands + np.diff(np.vstack([lead, end]), axis=0) / robot.dt


def servo_preload(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
) -> NDArray[np.float64]:
    """The set-point lead ``f(t_0)`` (2,) the ``intvelocity`` servos start from with
    ``shape_commands(..., preload=True)``; zeros for ``velocity`` actuators."""
    return servo_lead_ends(robot, commands, shell_rates, acceleration=acceleration)[0]


def servo_lead_ends(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The set-point lead (2,) at the first step (:func:`servo_preload`) and the one that
    ``shape_commands(..., keep_end=True)`` leaves in the servos after the last step; zeros for
    ``velocity`` actuators."""
    tau1, tau2 = robot.servo_lead
    if commands.shape[0] < 2 or (tau1 == 0.0 and tau2 == 0.0):
        return np.zeros(commands.shape[1]), np.zeros(commands.shape[1])
    lead = _lead(robot, commands, shell_rates, acceleration)
    return lead[0].copy(), lead[-1].copy()


def with_setpoint(robot: SimRobot, state: NDArray[np.float64], lead: NDArray[np.float64]):
    """The full physics ``state`` with ``lead`` added to the rotor servos' set-points ``act``."""
    out = np.array(state, dtype=float, copy=True)
    if robot.model.na == 0 or not np.any(lead):
        return out
    for pair, i in enumerate(_setpoint_index(robot)):
        if i >= 0:
            out[i] += lead[pair]
    return out


def _setpoint_index(robot: SimRobot) -> tuple[int, int]:
    """Where the pairs' servo set-points ``act`` are in a full physics state (−1: none)."""
    model = robot.model
    offset = 1 + model.nq + model.nv  # mjSTATE_FULLPHYSICS: time, qpos, qvel, act, ...
    adr = [int(model.actuator_actadr[a]) for a in robot.actuator_ids]
    return (offset + adr[0] if adr[0] >= 0 else -1, offset + adr[1] if adr[1] >= 0 else -1)


def setpoints(robot: SimRobot, state: NDArray[np.float64]) -> tuple[float, float]:
    """The rotor servos' set-points ``act`` in the full physics ``state`` (0 without one)."""
    s0, s1 = (float(state[i]) if i >= 0 else 0.0 for i in _setpoint_index(robot))
    return s0, s1


def actuator_forces(
    robot: SimRobot, states: NDArray[np.float64], ctrl: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Force of the two rotor pair actuators at every state (N, 2), as MuJoCo computes it
    (``gain · (act or ctrl) + bias0 + bias1 · length + bias2 · velocity``, clamped to
    ``forcerange``), and the largest unclamped |force| / forcerange.

    The actuators drive the pair tendons, whose length and velocity are the pair's mean angle
    and speed (coefficients ½, ½). ``ctrl`` (N − 1, 2) is the control of each step (the state
    before the last one has it; the last state gets force 0). Cross-checked against
    ``data.actuator_force`` in the tests.
    """
    model = robot.model
    n = states.shape[0]
    out = np.zeros((n, 2))
    if n < 2:
        return out, 0.0
    nq, nv = model.nq, model.nv
    qpos, qvel = states[:-1, 1 : 1 + nq], states[:-1, 1 + nq : 1 + nq + nv]
    peak = 0.0
    for pair, a in enumerate(robot.actuator_ids):
        length = qpos[:, robot.rotor_qpos[pair]].mean(axis=1)
        speed = qvel[:, robot.rotor_dof[pair]].mean(axis=1)
        adr = int(model.actuator_actadr[a])
        drive = states[:-1, 1 + nq + nv + adr] if adr >= 0 else ctrl[: n - 1, pair]
        g, b = model.actuator_gainprm[a], model.actuator_biasprm[a]
        force = g[0] * drive + b[0] + b[1] * length + b[2] * speed
        if model.actuator_forcelimited[a]:
            lo, hi = model.actuator_forcerange[a]
            peak = max(peak, float(np.max(np.maximum(force / hi, force / lo))))
            force = np.clip(force, lo, hi)
        out[:-1, pair] = force
    return out, peak
