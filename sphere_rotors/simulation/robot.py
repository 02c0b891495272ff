"""The simulated robot: one object, built once per scenario, that every MuJoCo consumer receives.

It holds the compiled MJCF model and everything that is read from it: the reduced-model
parameters (the model's own and the planner's, which may carry a deliberate k error), the
addresses of the shell and rotor joints and actuators, the actuators' limits and servo gains, the
friction coefficient and gravity, the measured resting height and contact point, and the geometry
the recording and the video draw. Playback, checks, closed loop, recording and video take a
:class:`SimRobot`; no other module compiles the model or reads its radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..planning.params import RobotParams
from ..planning.plan import Plan
from ..planning.timing.limits import FrictionCone, RotorSpeedLimit, RotorTorqueLimit, TimeLimits
from ..planning.timing.options import TimingOptions
from ..planning.timing.time_plan import TimePlan, time_plan
from .mass_offset import move_com
from .mjcf import (
    ACTUATORS,
    FREE_JOINT,
    ROTOR_BODIES,
    SHELL_BODY,
    SHELL_GEOM,
    ModelParams,
    compile_model,
    params_from_model,
    robot_spec,
)

#: Settling time at rest used to measure the resting height [s].
SETTLE_TIME = 0.3
GRAVITY_FALLBACK = 9.81


@dataclass(frozen=True)
class RobotGeometry:
    """What the 3-D views draw: shell radius and, per rotor pair, rim centres/size and marks
    (shell frame)."""

    R: float
    rotor_centres: dict[str, NDArray[np.float64]]  # pair -> (2, 3)
    rotor_radius: float
    rotor_half_width: float
    mark_centres: dict[str, NDArray[np.float64]]  # pair -> (2, 3)
    mark_half_size: float

    @classmethod
    def default(cls, R: float = 1.0) -> RobotGeometry:
        """A generic drawing (for synthetic traces that have no model)."""
        d = 0.35 * R
        return cls(
            R=R,
            rotor_centres={"x": np.array([[d, 0, 0], [-d, 0, 0]]),
                           "y": np.array([[0, d, 0], [0, -d, 0]])},
            rotor_radius=0.35 * R, rotor_half_width=0.02 * R,
            mark_centres={"x": np.array([[d, 0, 0.3 * R], [-d, 0, 0.3 * R]]),
                          "y": np.array([[0, d, 0.3 * R], [0, -d, 0.3 * R]])},
            mark_half_size=0.03 * R,
        )  # fmt: skip

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> RobotGeometry:
        """Read the geometry from a compiled model of the robot (rims and marks by name)."""
        R = float(model.geom(SHELL_GEOM).size[0])
        centres, marks = {}, {}
        rim_size = np.array([0.35 * R, 0.02 * R])
        mark_size = 0.03 * R
        for pair, bodies in ROTOR_BODIES.items():
            centres[pair] = np.array([model.body(b).pos for b in bodies], dtype=float)
            ms = []
            for b in bodies:
                rim_size = np.asarray(model.geom(f"{b}_rim").size[:2], dtype=float)
                mark = model.geom(f"{b}_mark")
                ms.append(model.body(b).pos + mark.pos)
                mark_size = float(np.max(mark.size))
            marks[pair] = np.array(ms, dtype=float)
        return cls(
            R=R, rotor_centres=centres, rotor_radius=float(rim_size[0]),
            rotor_half_width=float(rim_size[1]), mark_centres=marks, mark_half_size=mark_size,
        )  # fmt: skip


@dataclass(frozen=True)
class SimRobot:
    """The MJCF robot of one scenario and everything read from it once.

    Attributes
    ----------
    model : mujoco.MjModel
        The compiled model (robot on a floor). Treat as read-only.
    physical : ModelParams
        Reduced-model quantities of the model (R, M, Jzz, Jxx, Jr, k, c) and whether its mass
        distribution can exist (``physically_possible``, ``note``).
    params : RobotParams
        The model's own reduced-model parameters (the rotor controller's and the checks' view),
        taken about the contact point MuJoCo realises at rest (``contact_lever``): its soft
        contact rolls the shell on a radius half the penetration short of the geometric one,
        which lowers k by ``2 (k - 1) (R - lever) / R`` (3.6e-6 at k = 10 on the shipped
        floor), enough to bend a 100 m roll by millimetres (docs/guide/minimum-time.md).
    planner_params : RobotParams
        What the planner uses: ``params`` with k × ``planner_k_scale`` (a deliberately wrong
        model when the scale is not 1).
    actuator : str
        ``"intvelocity"`` or ``"velocity"``.
    actuator_ids : (int, int)
        Actuators of the (x, y) rotor pairs; ``ctrl`` is the pair speed relative to the shell.
    free_qpos, free_dof : int
        Addresses of the shell's free joint: position (3) then quaternion (w, x, y, z) in qpos;
        linear (world) then angular (body) velocity in qvel.
    rotor_qpos, rotor_dof : ndarray, shape (2, 2)
        qpos / qvel addresses of the rotor joints, per pair (x, y) and rotor (a, b).
    shell_body, shell_geom : int
        Ids of the shell body and its collision sphere.
    ctrl_limit, force_limit : float
        Symmetric ctrlrange [rad/s] and forcerange [N m] of the rotor actuators (inf: unlimited).
    mu : float
        Sliding friction of the shell-floor contact (the shell's geom has priority).
    gravity : float
        |g| [m/s²].
    servo_lead : (float, float)
        Set-point lead ``(kv / kp, Jr / kp)`` [s, s²] of ``intvelocity`` servos, (0, 0) for
        ``velocity`` actuators (see :func:`sphere_rotors.simulation.playback.shape_commands`).
    rest_height : float
        Resting height of the centre on the floor, measured by letting the model settle [m].
    contact_lever : float
        Distance from the centre down to MuJoCo's contact point at rest, measured at the same
        time (``R`` less half the penetration) [m].
    geometry : RobotGeometry
        What the recording and the video draw.
    """

    model: mujoco.MjModel = field(repr=False)
    physical: ModelParams
    params: RobotParams
    planner_params: RobotParams
    actuator: str
    actuator_ids: tuple[int, int]
    free_qpos: int
    free_dof: int
    rotor_qpos: NDArray[np.intp] = field(repr=False)
    rotor_dof: NDArray[np.intp] = field(repr=False)
    shell_body: int
    shell_geom: int
    ctrl_limit: float
    force_limit: float
    mu: float
    gravity: float
    servo_lead: tuple[float, float]
    rest_height: float
    contact_lever: float
    geometry: RobotGeometry = field(repr=False)

    @property
    def R(self) -> float:
        """Radius of the shell [m]."""
        return self.params.R

    @property
    def dt(self) -> float:
        """The model's timestep (= the control step) [s]."""
        return float(self.model.opt.timestep)

    def time_limits(self, options: Any = None) -> TimeLimits:
        """The limits of time planning on this robot: its friction μ, the ``ctrlrange`` and
        ``forcerange`` of the rotor actuators (the tightest), gravity and rotor inertia, with the
        margins of ``options``: :class:`~sphere_rotors.planning.timing.TimingOptions` or any
        options holding them, such as a scenario's ``[simulation]`` (default: the defaults)."""
        opts = TimingOptions() if options is None else TimingOptions.of(options)
        p = self.params
        return TimeLimits(
            friction=FrictionCone(mu=self.mu, margin=opts.friction_margin, R=p.R, g=self.gravity),
            speed=RotorSpeedLimit(ctrlrange=self.ctrl_limit, margin=opts.speed_margin),
            torque=RotorTorqueLimit(forcerange=self.force_limit, margin=opts.force_margin, Jr=p.Jr),
            robot=p,
        )

    def time_plan(self, plan: Plan, timing: Any = None, *,
                  time_scale: float | None = None) -> TimePlan:  # fmt: skip
        """``plan`` timed for execution on this robot: ``timing``'s law under :meth:`time_limits`
        with its margins (:func:`~sphere_rotors.planning.timing.time_plan`; ``timing`` as for
        :meth:`time_limits`, ``time_scale`` forces a uniform factor)."""
        opts = TimingOptions() if timing is None else TimingOptions.of(timing)
        return time_plan(plan, self.time_limits(opts), opts.law, time_scale=time_scale)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, *, planner_k_scale: float = 1.0) -> SimRobot:
        """Read everything from a compiled model of the robot (no compile)."""
        physical = params_from_model(model)
        height, lever = _rest_contact(model)
        params = physical.to_robot_params(lever)
        planner = params
        if planner_k_scale != 1.0:
            planner = RobotParams(
                R=params.R, k=params.k * planner_k_scale, c=params.c,
                source=f"{params.source}, k × {planner_k_scale:g}",
            )  # fmt: skip
        ids = (model.actuator(ACTUATORS[0]).id, model.actuator(ACTUATORS[1]).id)
        integrator = model.actuator_dyntype[ids[0]] == mujoco.mjtDyn.mjDYN_INTEGRATOR
        qpos = [[int(model.joint(n).qposadr[0]) for n in names] for names in ROTOR_BODIES.values()]
        dof = [[int(model.joint(n).dofadr[0]) for n in names] for names in ROTOR_BODIES.values()]
        g = float(np.linalg.norm(model.opt.gravity))
        return cls(
            model=model, physical=physical, params=params, planner_params=planner,
            actuator="intvelocity" if integrator else "velocity", actuator_ids=ids,
            free_qpos=int(model.joint(FREE_JOINT).qposadr[0]),
            free_dof=int(model.joint(FREE_JOINT).dofadr[0]),
            rotor_qpos=np.array(qpos), rotor_dof=np.array(dof),
            shell_body=model.body(SHELL_BODY).id, shell_geom=model.geom(SHELL_GEOM).id,
            ctrl_limit=_symmetric_limit(model, ids, "ctrl"),
            force_limit=_symmetric_limit(model, ids, "force"),
            mu=float(model.geom_friction[model.geom(SHELL_GEOM).id][0]),
            gravity=g if g > 0 else GRAVITY_FALLBACK,
            servo_lead=_servo_lead(model, ids[0], physical.Jr, integrator),
            rest_height=height, contact_lever=lever,
            geometry=RobotGeometry.from_model(model),
        )  # fmt: skip


def _symmetric_limit(model: mujoco.MjModel, ids: tuple[int, int], kind: str) -> float:
    limited = getattr(model, f"actuator_{kind}limited")
    ranges = getattr(model, f"actuator_{kind}range")
    return min(float(min(-ranges[a][0], ranges[a][1])) if limited[a] else math.inf for a in ids)


def _servo_lead(model: mujoco.MjModel, a: int, Jr: float, integrator: bool) -> tuple[float, float]:
    if not integrator:
        return 0.0, 0.0
    kp = float(model.actuator_gainprm[a][0])
    kv = -float(model.actuator_biasprm[a][2])
    if kp <= 0.0:
        return 0.0, 0.0
    return kv / kp, Jr / kp


def _rest_contact(model: mujoco.MjModel, settle_time: float = SETTLE_TIME) -> tuple[float, float]:
    """Resting height of the shell centre on the floor and the distance from the centre down to
    the contact point, measured by letting the model settle [m]."""
    data = mujoco.MjData(model)
    a = int(model.joint(FREE_JOINT).qposadr[0])
    shell = model.geom(SHELL_GEOM).id
    R = float(model.geom_size[shell][0])
    data.qpos[a + 2] = R
    for _ in range(max(1, round(settle_time / model.opt.timestep))):
        mujoco.mj_step(model, data)
    height = float(data.qpos[a + 2])
    below = [height - float(c.pos[2]) for c in data.contact[: data.ncon] if shell in c.geom]
    return height, (below[0] if below else R)


def build_robot(
    *,
    k: float | None = None,
    c: float | None = None,
    R: float | None = None,
    mu: float | None = None,
    com_offset: tuple[float, float, float] | None = None,
    actuator: str = "intvelocity",
    planner_k_scale: float = 1.0,
) -> SimRobot:
    """Build the robot: the shipped MJCF scene, edited in code to the requested parameters
    (:func:`sphere_rotors.simulation.mjcf.robot_spec`; ``com_offset``, the centre of mass
    from the sphere's centre in the shell frame [m], by
    :func:`~sphere_rotors.simulation.mass_offset.move_com`), compiled once more, and read once.

    Raises
    ------
    ModelError
        If the variant cannot be built (the message names the parameter).
    """
    spec = robot_spec(k=k, c=c, R=R, mu=mu, actuator=actuator)
    if com_offset is not None:
        move_com(spec, com_offset)
    return SimRobot.from_model(compile_model(spec), planner_k_scale=planner_k_scale)
