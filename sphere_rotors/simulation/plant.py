"""The faulted plant: the MuJoCo robot with the faults of :mod:`sphere_rotors.simulation.faults` applied.

Plant-parameter faults are a model variant built with MjSpec (as :func:`sphere_rotors.simulation.mjcf.
robot_spec` builds every variant) and compiled once per scenario (:func:`plant_for`). Run-time
faults act step by step on one MuJoCo run (:class:`PlantRun`): a speed scale, command noise and
lag on the ``ctrl`` sent, pushes through ``xfrc_applied``, a floor patch through the shell's friction (the
shell's geom has contact priority, so its μ is the contact's), and the state estimate a closed
loop receives: noise and delay, or (``estimator = "eskf"``) the filter's estimate from the
sensors sampled on the true pose (:class:`~sphere_rotors.simulation.sensing.FilteredPose`). All noise comes from one seeded generator per run, so a run is
reproducible. State order (ϑ, ϕ, ψ, x, y); quaternions (w, x, y, z).
"""

from __future__ import annotations

import collections
import copy
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..estimation.run import AccuracyReport
from .faults import Faults
from .mass_offset import move_com
from .mjcf import ACTUATORS, SHELL_BODY, ModelError, compile_model, robot_spec
from .playback import initial_physics_state
from .robot import SimRobot
from .scenario import Scenario
from .sensing import FilteredPose, goal_margin

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: Relative difference (of R) between the scenario's and the built robot's CoM offsets allowed.
_COM_TOL = 1e-9


def plant_for(scenario: Scenario, nominal: SimRobot) -> SimRobot:
    """The robot MuJoCo simulates for ``scenario``: ``nominal`` itself when ``[faults]`` leaves
    the plant alone, else a variant with the faulted mass distribution and actuators.

    The variant keeps the nominal actuators (servo gains, force and speed ranges), scaled only by
    ``servo_bandwidth`` and, for the weak pair, ``weak_force`` and ``weak_speed``. A k or R error
    keeps c (10) at the nominal × ``plant_c_scale``; a mass error scales every body's mass and
    inertia, so k and c stay the same.

    Raises
    ------
    ModelError
        When the variant cannot be built (the message names the parameter).
    """
    f, r = scenario.faults, scenario.robot
    # The nominal robot carries [robot] com_offset (build_robot builds it in); one built without
    # it would simulate a balanced robot for an unbalanced scenario, silently.
    d = math.sqrt(sum(x * x for x in r.com_offset))
    if abs(nominal.physical.com_offset - d) > _COM_TOL * nominal.physical.R:
        raise ModelError(
            f"[robot] com_offset = {list(r.com_offset)} m, but the robot to simulate has its "
            f"centre of mass {nominal.physical.com_offset:.6g} m from the centre (built without "
            "the offset; build_robot(com_offset=...) builds it in): refused rather than simulate "
            "another robot"
        )
    if not f.plant_changed:
        return nominal
    sim, p = scenario.simulation, nominal.physical
    inertia_changed = f.plant_k_scale != 1.0 or f.plant_c_scale != 1.0
    spec = robot_spec(
        k=p.k * f.plant_k_scale if inertia_changed else r.k,
        c=p.c * f.plant_c_scale if inertia_changed else r.c,
        R=p.R * f.plant_R_scale if f.plant_R_scale != 1.0 else r.R,
        mu=r.mu, actuator=sim.actuator,
    )  # fmt: skip
    move_com(spec, r.com_offset)  # the nominal robot's (zero: untouched)
    bodies = [spec.body(SHELL_BODY), *spec.body(SHELL_BODY).find_all(mujoco.mjtObj.mjOBJ_BODY)]
    if f.plant_mass_scale != 1.0:
        for body in bodies:
            body.mass = body.mass * f.plant_mass_scale
            full = np.asarray(body.fullinertia)
            if not np.isnan(full[0]):
                body.fullinertia = list(full * f.plant_mass_scale)
            else:
                body.inertia = list(np.asarray(body.inertia) * f.plant_mass_scale)
    offset = np.array([f.com_offset_x, f.com_offset_y, f.com_offset_z]) * p.R * f.plant_R_scale
    if offset.any():  # the shell body's mass moves so that the robot's centre of mass does
        shell = spec.body(SHELL_BODY)
        total = sum(b.mass for b in bodies)
        shell.ipos = list(np.asarray(shell.ipos) + offset * total / shell.mass)
    _nominal_actuators(spec, nominal, f)
    return SimRobot.from_model(compile_model(spec))


def _nominal_actuators(spec: mujoco.MjSpec, nominal: SimRobot, f: Faults) -> None:
    """The nominal robot's actuator gains and ranges, with the actuator faults applied."""
    m = nominal.model
    b = f.servo_bandwidth
    for pair, name in zip(("x", "y"), ACTUATORS, strict=True):
        act, a = spec.actuator(name), m.actuator(name).id
        gain, bias = m.actuator_gainprm[a].copy(), m.actuator_biasprm[a].copy()
        # intvelocity: kp = Jr ω², kv = 2 ζ ω Jr; velocity: kv = Jr ω (model README step 8).
        integrator = m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_INTEGRATOR
        gain[0] *= b * b if integrator else b
        bias[1] *= b * b
        bias[2] *= b
        act.gainprm, act.biasprm = list(gain), list(bias)
        weak = f.weak_pair == pair
        act.forcerange = list(m.actuator_forcerange[a] * (f.weak_force if weak else 1.0))
        act.ctrlrange = list(m.actuator_ctrlrange[a] * (f.weak_speed if weak else 1.0))


class PlantRun:
    """One MuJoCo run of the plant with its run-time faults: stepping, disturbances, estimate.

    Parameters
    ----------
    plant : SimRobot
        The robot simulated (:func:`plant_for`).
    faults : Faults
    seed : int
        Seed of the run's generator (:meth:`Faults.noise_seed`).
    start, goal : array_like, shape (5,)
        The run's start and goal (the floor patch is placed between them).
    """

    def __init__(
        self,
        plant: SimRobot,
        faults: Faults,
        seed: int,
        start: NDArray[np.float64] | tuple[float, ...],
        goal: NDArray[np.float64] | tuple[float, ...],
    ) -> None:
        self.plant, self.faults = plant, faults
        patch = faults.patch_friction is not None and faults.patch_radius > 0
        # The patch edits the shell's friction during the run: on a private copy of the model.
        self.model = copy.copy(plant.model) if patch else plant.model
        self.data = mujoco.MjData(self.model)
        command_seq, estimate_seq = np.random.SeedSequence(seed).spawn(2)
        self._command_rng = np.random.default_rng(command_seq)
        self._estimate_rng = np.random.default_rng(estimate_seq)
        dt = plant.dt
        self.dt = dt
        self.lag = 1.0 - math.exp(-dt / faults.actuator_lag) if faults.actuator_lag > 0 else 1.0
        self._sent = np.zeros(2)
        s, g = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
        self.patch: tuple[float, float, float, float, float] | None = None
        if patch and faults.patch_friction is not None:
            centre = s[3:5] + faults.patch_at * (g[3:5] - s[3:5])
            self.patch = (float(centre[0]), float(centre[1]), float(faults.patch_radius),
                          float(faults.patch_friction), float(plant.mu))  # fmt: skip
        b = faults.push_bearing
        force = faults.push_impulse / faults.push_duration
        self.push_force = (force * math.cos(b), force * math.sin(b))
        self.pushes = [(faults.push_time + i * faults.push_interval,
                        faults.push_time + i * faults.push_interval + faults.push_duration)
                       for i in range(faults.push_count)] if faults.push_impulse > 0 else []  # fmt: skip
        self.delay_steps = round(faults.estimate_delay / dt)
        self._poses: collections.deque[tuple[NDArray[np.float64], float, float]] = (
            collections.deque(maxlen=self.delay_steps + 1)
        )
        self.warmstart: NDArray[np.float64] | None = None
        #: The sensors and the filter (``estimator = "eskf"``); None: the raw path. The
        #: controller's radius is the nominal one (the plant's is the nominal × plant_R_scale).
        self.filter = (FilteredPose(faults, seed, plant.physical.R / faults.plant_R_scale)
                       if faults.filtered else None)  # fmt: skip

    # -- state

    def reset(self, start: NDArray[np.float64] | tuple[float, ...]) -> NDArray[np.float64]:
        """Put the plant at rest at ``start``; returns the full physics state."""
        state, warm = initial_physics_state(self.plant, tuple(map(float, start)))
        mujoco.mj_setState(self.model, self.data, state, _FULL)
        self.data.qacc_warmstart[:] = warm
        self._sent[:] = 0.0
        self._poses.clear()
        if self.filter is not None:
            self.filter.start(self.data.time, *self._true_pose(), self.encoders())
        self.observe()
        return state

    def set_physics_state(self, state: NDArray[np.float64]) -> None:
        """Put the plant in the full physics ``state`` (of :meth:`physics_state`); the solver's
        warm start is kept."""
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=float), _FULL)

    def physics_state(self, out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        buf = np.empty(mujoco.mj_stateSize(self.model, _FULL)) if out is None else out
        mujoco.mj_getState(self.model, self.data, buf, _FULL)
        return buf

    def observe(self) -> None:
        """Record the true pose for a delayed estimate, or hand it to the sensors (called after
        every step)."""
        if self.filter is not None:
            if not self.filter.started:  # a run not reset: the sensors start here
                self.filter.start(self.data.time, *self._true_pose(), self.encoders())
            elif self.filter.due(self.data.time):
                self.filter.observe(self.data.time, *self._true_pose(), self.encoders())
        elif self.delay_steps:
            q, a = self.data.qpos, self.plant.free_qpos
            self._poses.append((q[a + 3 : a + 7].copy(), float(q[a]), float(q[a + 1])))

    def estimate(self) -> tuple[NDArray[np.float64], float, float]:
        """The pose the controller sees: the true one ``estimate_delay`` ago (or the earliest
        recorded), with the estimate noise: orientation exp(ε) ⊗ q, position + δ; or the
        filter's estimate (``estimator = "eskf"``)."""
        if self.filter is not None:
            if not self.filter.started:
                self.observe()
            return self.filter.estimate(self.data.time, *self._true_pose())
        if self.delay_steps:
            quat, x, y = self._poses[0]
        else:
            q, a = self.data.qpos, self.plant.free_qpos
            quat, x, y = q[a + 3 : a + 7], float(q[a]), float(q[a + 1])
        f = self.faults
        if f.angle_noise > 0:
            quat = _rotate(quat, self._estimate_rng.normal(0.0, f.angle_noise, 3))
        if f.position_noise > 0:
            dx, dy = self._estimate_rng.normal(0.0, f.position_noise, 2)
            x, y = x + float(dx), y + float(dy)
        return quat, x, y

    def momentum(self, nominal: SimRobot) -> NDArray[np.float64]:
        """The angular momentum about the contact point the controller estimates (world axes):
        ``L = J ω + Jr (q̇1 n1 + q̇2 n2)`` from the gyro (the shell's angular velocity, with
        ``rate_noise``; with the filter, its orientation and the last gyro sample less its bias
        estimate) and the rotor encoders, with the *nominal* robot's inertias
        (J = diag(Jxx, Jxx, Jzz) about the contact point). Zero on every motion of the reduced
        model (6); a push leaves it non-zero for good (nothing but the contact acts there)."""
        v, p = self.data.qvel, nominal.physical
        if self.filter is not None:
            if not self.filter.started:
                self.observe()
            rot, w = self.filter.shell_rate()
            paired = self.filter.rotor_speeds()  # over the gyro's own interval
        else:
            paired = None
            rot = self._true_pose()[0]
            w = rot @ v[self.plant.free_dof + 3 : self.plant.free_dof + 6]
        if self.faults.rate_noise > 0:
            w = w + self._estimate_rng.normal(0.0, self.faults.rate_noise, 3)
        speeds = v[self.plant.rotor_dof].mean(axis=1) if paired is None else paired
        h = speeds[0] * rot[:, 0] + speeds[1] * rot[:, 1]
        return np.array([p.Jxx, p.Jxx, p.Jzz]) * w + p.Jr * h

    def encoders(self) -> NDArray[np.float64]:
        """The rotor pairs' angles now [rad] (each pair's mean, as ``Trace.rotor_angle``)."""
        return self.data.qpos[self.plant.rotor_qpos].mean(axis=1)

    def _true_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """MuJoCo's shell orientation ``[n1 | n2 | n3]`` and centre (x, y) now."""
        q, a = self.data.qpos, self.plant.free_qpos
        flat = np.empty(9)
        mujoco.mju_quat2Mat(flat, q[a + 3 : a + 7])
        return flat.reshape(3, 3), np.array([q[a], q[a + 1]])

    def goal_margin(self, goal: NDArray[np.float64]) -> float:
        """What a goal test on the estimate adds to the true error at ``goal``, from the sensor
        levels (:func:`~sphere_rotors.simulation.sensing.goal_margin`; 0: the raw path)."""
        return 0.0 if self.filter is None else goal_margin(self.faults, self.filter.radius, goal)

    def estimator_accuracy(self) -> AccuracyReport | None:
        """The filter's estimates handed out so far against the truth (None: the raw path)."""
        return None if self.filter is None else self.filter.accuracy()

    # -- one step

    def command(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The ``ctrl`` the servos receive for the command ``u`` (2,): the drivers' speed scale,
        noise, then the lag. MuJoCo clamps it to the plant's ctrlrange (a weak pair saturates
        there)."""
        f = self.faults
        v = u
        if f.speed_scale_x != 1.0 or f.speed_scale_y != 1.0:
            v = v * np.array([f.speed_scale_x, f.speed_scale_y])
        if f.command_noise > 0:
            v = v + self._command_rng.normal(0.0, f.command_noise, 2)
        self._sent += self.lag * (v - self._sent)
        return self._sent.copy()

    def disturb(self) -> None:
        """Apply the pushes and the patch's friction for the coming step."""
        d = self.data
        if self.pushes:
            t = d.time
            on = any(t0 <= t + 1e-12 < t1 for t0, t1 in self.pushes)
            fx, fy = self.push_force if on else (0.0, 0.0)
            xf = d.xfrc_applied[self.plant.shell_body]
            xf[0], xf[1] = fx, fy
        if self.patch is not None:
            cx, cy, r, mu_in, mu_out = self.patch
            a = self.plant.free_qpos
            inside = math.hypot(d.qpos[a] - cx, d.qpos[a + 1] - cy) <= r
            self.model.geom_friction[self.plant.shell_geom, 0] = mu_in if inside else mu_out


def _rotate(quat: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp(v) ⊗ quat for a world-frame rotation vector v."""
    out = np.empty(4)
    dq = np.empty(4)
    angle = float(np.linalg.norm(v))
    mujoco.mju_axisAngle2Quat(dq, v / max(angle, 1e-300), angle)
    mujoco.mju_mulQuat(out, dq, quat)
    return out
