"""Faults and disturbances as data: the ``[faults]`` table of a scenario or a campaign spec.

One frozen options class, :class:`Faults`, each field declared once with
:func:`~sphere_rotors.planning.schema.option` (unit, default = no fault, supported range, help),
so the TOML key, the CLI flag, the JSON echo, the campaign column and the docs' table all follow
from it. MuJoCo-free: :mod:`sphere_rotors.simulation.plant` builds the faulted plant (an MjSpec
variant) and applies the run-time faults step by step, for open-loop and closed-loop runs alike.
State order (ϑ, ϕ, ψ, x, y).

Three kinds of fault:

- **plant parameters** (the MJCF robot differs from the planner's and the controller's nominal
  model): k, c, R, mass, centre-of-mass offset, a weak or saturating rotor pair, a slower servo;
- **run-time disturbances** (applied at every control step of the MuJoCo run): rotor command
  noise, actuator lag, external pushes, a floor patch of another friction;
- **state estimation** (what the closed loop sees; an open loop sees nothing): either the raw
  path (``estimator = "none"``: the true pose, delayed, plus white noise) or a sensor suite
  (gyro with bias, attitude and position sensors at their own rates and delays) fused by the
  error-state Kalman filter of :mod:`sphere_rotors.estimation` (``estimator = "eskf"``).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace
from typing import Any

from ..planning.params import ParameterError
from ..planning.schema import Options, option, options_of

#: Rotor pairs by name (the x pair's axis is the shell's n1, the y pair's n2).
PAIRS = ("x", "y")
#: What produces the closed loop's estimate: the raw path or the filter.
ESTIMATORS = ("none", "eskf")
#: The sensors' default levels (issue 34; sources in :mod:`sphere_rotors.estimation.sensors`,
#: not imported here so that reading a scenario stays light): a BNO085's game rotation vector,
#: dynamic (2.5°); an MPU-6050's rate noise (0.05 °/s) and a residual bias ≤ 0.5 °/s; motion
#: capture's position (1 mm); a 20 ms delay.
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class Faults(Options):
    """Faults and disturbances of one run (the ``[faults]`` table); the defaults are no fault.

    Attributes
    ----------
    plant_k_scale, plant_c_scale, plant_R_scale, plant_mass_scale : float
        The MuJoCo plant's k (9), c (10), radius and total mass are the nominal model's × these.
        The actuators (servo gains, force and speed ranges) stay the nominal ones. Mass alone
        leaves k and c (and so the reduced model) unchanged; it shows through the torque the
        rotors need.
    com_offset_x, com_offset_y, com_offset_z : float
        Offset of the robot's centre of mass from the sphere's centre along the shell axes n1,
        n2, n3, as a fraction of R; gravity then exerts a torque the reduced model lacks.
    weak_pair, weak_force, weak_speed
        The rotor pair (``""``: none) whose force range and saturation speed are these fractions
        of the nominal ones (MuJoCo clamps the command at the weak ctrlrange).
    servo_bandwidth : float
        The plant's rotor servo bandwidth as a fraction of the nominal one.
    speed_scale_x, speed_scale_y
        A motor driver's speed error: the pair's servo receives its command × this, so the rotor
        spins that much faster or slower than told (MuJoCo still clamps at the ctrlrange). The
        controller does not know it; it reads the true speeds from the encoders.
    command_noise, actuator_lag
        White noise on each rotor command at every step [rad/s]; a first-order lag [s].
    push_impulse, push_time, push_bearing, push_duration, push_count, push_interval
        ``push_count`` horizontal impulses at the shell's centre, direction ``push_bearing``
        from the x axis, each spread over ``push_duration``, the first at ``push_time``.
    patch_friction, patch_radius, patch_at
        A disc of floor with another μ (none: no patch), its radius, and its centre as the
        fraction of the way from the start's (x, y) to the goal's.
    angle_noise, position_noise, estimate_delay, rate_noise
        The state estimate the closed loop sees: orientation noise (a rotation vector, per
        axis), position noise (per coordinate), its age, and the gyro's noise.
    estimator : str
        ``"none"`` (the raw path above) or ``"eskf"``: the closed loop's pose and shell rate
        come from the error-state filter fed by the sensors below, sampled on the true MuJoCo
        pose (the raw fields above must then be 0).
    attitude_noise, attitude_rate, attitude_delay
        The attitude sensor (a fused IMU's orientation): rotation-vector error per axis (std)
        [rad], output rate [Hz], delay from sampling to the filter [s].
    gyro_noise, gyro_bias, gyro_bias_walk, gyro_rate
        The rate gyro: white noise of one sample per axis [rad/s], largest initial bias per
        axis (drawn uniformly within ±) [rad/s], density of its random walk [rad/s/√s], sample
        rate [Hz].
    xy_noise, xy_rate, xy_delay
        The position sensor of the centre (motion capture): error per coordinate (std) [m],
        rate [Hz], delay [s]. The noises' lower bound (1e-6) keeps the filter's measurement
        model regular.
    sensor_settle : float
        Time the robot rests at its start with the sensors and the filter running before the
        loop starts [s] (a robot waits while its estimate settles; MuJoCo is not stepped).
    seed : int or None
        Seed of the noise generator; none derives one from the scenario's name, so a run is
        reproducible and the cases of a campaign draw different noise.
    """

    plant_k_scale: float = option(1.0, ge=0.25, le=4.0, group="plant",
                                  help="plant k = nominal k × this")  # fmt: skip
    plant_c_scale: float = option(1.0, ge=0.25, le=4.0, group="plant",
                                  help="plant c = nominal c × this")  # fmt: skip
    plant_R_scale: float = option(1.0, ge=0.5, le=2.0, group="plant",
                                  help="plant radius = nominal R × this")  # fmt: skip
    plant_mass_scale: float = option(1.0, ge=0.25, le=4.0, group="plant",
                                     help="plant mass = nominal × this")  # fmt: skip
    com_offset_x: float = option(0.0, ge=-0.2, le=0.2, unit="R", group="plant",
                                 help="centre-of-mass offset along n1")  # fmt: skip
    com_offset_y: float = option(0.0, ge=-0.2, le=0.2, unit="R", group="plant",
                                 help="centre-of-mass offset along n2")  # fmt: skip
    com_offset_z: float = option(0.0, ge=-0.2, le=0.2, unit="R", group="plant",
                                 help="centre-of-mass offset along n3")  # fmt: skip
    weak_pair: str = option("", choices=("", *PAIRS), group="plant",
                            help='the weak rotor pair: "" (none), "x" or "y"')  # fmt: skip
    weak_force: float = option(1.0, ge=0.01, le=1.0, group="plant",
                               help="the weak pair's force range / the nominal")  # fmt: skip
    weak_speed: float = option(1.0, ge=0.01, le=1.0, group="plant",
                               help="the weak pair's saturation speed / the ctrlrange")  # fmt: skip
    servo_bandwidth: float = option(1.0, ge=0.05, le=10.0, group="plant",
                                    help="plant servo bandwidth / the nominal")  # fmt: skip
    speed_scale_x: float = option(1.0, ge=0.5, le=1.5, group="run time",
                                  help="the x pair's rotor speed = its command × this")  # fmt: skip
    speed_scale_y: float = option(1.0, ge=0.5, le=1.5, group="run time",
                                  help="the y pair's rotor speed = its command × this")  # fmt: skip
    command_noise: float = option(0.0, ge=0.0, le=100.0, unit="rad/s", group="run time",
                                  help="rotor command noise (std, every step)")  # fmt: skip
    actuator_lag: float = option(0.0, ge=0.0, le=1.0, unit="s", group="run time",
                                 help="first-order lag of the rotor commands")  # fmt: skip
    push_impulse: float = option(0.0, ge=0.0, le=100.0, unit="N s", group="run time",
                                 help="impulse of each push")  # fmt: skip
    push_time: float = option(1.0, ge=0.0, le=1e4, unit="s", group="run time",
                              help="time of the first push")  # fmt: skip
    push_bearing: float = option(0.0, ge=-1e4, le=1e4, unit="rad", group="run time",
                                 help="direction of the pushes (from the x axis)")  # fmt: skip
    push_duration: float = option(0.02, ge=0.001, le=1.0, unit="s", group="run time",
                                  help="duration of each push")  # fmt: skip
    push_count: int = option(1, ge=1, le=1000, group="run time",
                             help="number of pushes")  # fmt: skip
    push_interval: float = option(1.0, ge=0.01, le=1e4, unit="s", group="run time",
                                  help="time between pushes")  # fmt: skip
    patch_friction: float | None = option(None, ge=1e-3, le=1e2, group="run time",
                                          help="μ of a floor patch (none: no patch)")  # fmt: skip
    patch_radius: float = option(0.5, ge=0.0, le=1e6, unit="m", group="run time",
                                 help="radius of the patch")  # fmt: skip
    patch_at: float = option(0.5, ge=0.0, le=1.0, group="run time",
                             help="patch centre: fraction of the way start → goal")  # fmt: skip
    angle_noise: float = option(0.0, ge=0.0, le=0.5, unit="rad", group="estimate",
                                help="orientation estimate noise (std)")  # fmt: skip
    position_noise: float = option(0.0, ge=0.0, le=1.0, unit="m", group="estimate",
                                   help="position estimate noise (std)")  # fmt: skip
    estimate_delay: float = option(0.0, ge=0.0, le=1.0, unit="s", group="estimate",
                                   help="age of the state estimate")  # fmt: skip
    rate_noise: float = option(0.0, ge=0.0, le=10.0, unit="rad/s", group="estimate",
                               help="gyro noise (std)")  # fmt: skip
    estimator: str = option("none", choices=ESTIMATORS, group="sensors",
                            help='the closed loop\'s estimate: "none" (raw) or "eskf"')  # fmt: skip
    attitude_noise: float = option(2.5 * _DEG, ge=1e-6, le=0.5, unit="rad", group="sensors",
                                   help="attitude sensor error (std, per axis)")  # fmt: skip
    attitude_rate: float = option(100.0, ge=1.0, le=1e4, unit="Hz", group="sensors",
                                  help="attitude sensor output rate")  # fmt: skip
    attitude_delay: float = option(0.02, ge=0.0, le=1.0, unit="s", group="sensors",
                                   help="attitude sensor delay")  # fmt: skip
    gyro_noise: float = option(0.05 * _DEG, ge=0.0, le=1.0, unit="rad/s", group="sensors",
                               help="gyro white noise of one sample (std, per axis)")  # fmt: skip
    gyro_bias: float = option(0.5 * _DEG, ge=0.0, le=1.0, unit="rad/s", group="sensors",
                              help="gyro's largest initial bias per axis")  # fmt: skip
    gyro_bias_walk: float = option(1e-4, ge=0.0, le=1.0, unit="rad/s/√s", group="sensors",
                                   help="density of the gyro bias random walk")  # fmt: skip
    gyro_rate: float = option(200.0, ge=1.0, le=1e4, unit="Hz", group="sensors",
                              help="gyro sample rate")  # fmt: skip
    xy_noise: float = option(1e-3, ge=1e-6, le=1.0, unit="m", group="sensors",
                             help="position sensor error (std, per coordinate)")  # fmt: skip
    xy_rate: float = option(100.0, ge=1.0, le=1e4, unit="Hz", group="sensors",
                            help="position sensor rate")  # fmt: skip
    xy_delay: float = option(0.02, ge=0.0, le=1.0, unit="s", group="sensors",
                             help="position sensor delay")  # fmt: skip
    sensor_settle: float = option(2.0, ge=0.0, le=60.0, unit="s", group="sensors",
                                  help="rest with the filter running before the loop")  # fmt: skip
    seed: int | None = option(None, ge=0, le=2**32 - 1, group="estimate",
                              help="seed of the noise generator (none: from the scenario's "
                              "name)")  # fmt: skip

    def check_combination(self) -> None:
        """The filter replaces the raw path: its noise and delay fields must then be 0 (else
        the loop would see the filter's estimate and not the noise asked for)."""
        if self.estimator == "eskf":
            raw = [n for n in RAW_ESTIMATE_FIELDS if getattr(self, n) != 0]
            if raw:
                raise ParameterError(
                    f"{', '.join(raw)}: the raw estimate's noise and delay apply with "
                    'estimator = "none"; with "eskf" the sensors\' levels (attitude_noise, '
                    "gyro_noise, xy_noise, ...) apply: set them to 0"
                )

    # -- what kind of faults are present

    @property
    def plant_changed(self) -> bool:
        """The MuJoCo plant differs from the nominal model (a variant must be built)."""
        weak = self.weak_pair != "" and (self.weak_force < 1.0 or self.weak_speed < 1.0)
        return weak or any(getattr(self, n) != _DEFAULTS[n] for n in PLANT_FIELDS)

    @property
    def runtime(self) -> bool:
        """Something acts at every step (noise, lag, pushes, a patch): the run is stepped from
        Python instead of ``mujoco.rollout``."""
        return (
            self.speed_scale_x != 1.0
            or self.speed_scale_y != 1.0
            or self.command_noise > 0
            or self.actuator_lag > 0
            or self.push_impulse > 0
            or (self.patch_friction is not None and self.patch_radius > 0)
        )

    @property
    def estimation(self) -> bool:
        """The closed loop's state estimate is noisy or delayed."""
        return (self.angle_noise > 0 or self.position_noise > 0 or self.estimate_delay > 0
                or self.rate_noise > 0 or self.filtered)  # fmt: skip

    @property
    def filtered(self) -> bool:
        """The closed loop's estimate is the filter's (``estimator = "eskf"``)."""
        return self.estimator == "eskf"

    @property
    def nominal(self) -> bool:
        """No fault at all."""
        return not (self.plant_changed or self.runtime or self.estimation)

    def noise_seed(self, name: str) -> int:
        """The generator's seed: ``seed``, or one derived from the scenario ``name``."""
        return int(self.seed) if self.seed is not None else zlib.crc32(name.encode("utf-8"))

    def changed(self) -> dict[str, Any]:
        """The fields that differ from the defaults (JSON-ready), for reports."""
        return {o.name: getattr(self, o.attr) for o in options_of(Faults)
                if getattr(self, o.attr) != o.default}  # fmt: skip

    @property
    def sensor_delay(self) -> float:
        """The largest delay of the filter's sensors [s]."""
        return max(self.attitude_delay, self.xy_delay)


_DEFAULTS = {o.attr: o.default for o in options_of(Faults)}
#: The raw estimate path's fields (``estimator = "none"``).
RAW_ESTIMATE_FIELDS = ("angle_noise", "position_noise", "estimate_delay", "rate_noise")
#: Fields that change the compiled plant model (besides a weak pair).
PLANT_FIELDS = ("plant_k_scale", "plant_c_scale", "plant_R_scale", "plant_mass_scale",
                "com_offset_x", "com_offset_y", "com_offset_z", "servo_bandwidth")  # fmt: skip
#: The shipped model's floor friction μ (``models/sphere_rotors``: ``friction="1 0 0"``): a
#: ``[robot] friction`` below it is a fault of the floor.
MODEL_MU = 1.0


@dataclass(frozen=True)
class FaultGroup:
    """One fault as a counterfactual attribution removes it: options that are set back to their
    defaults together (:mod:`~sphere_rotors.simulation.attribution`).

    Attributes
    ----------
    name : str
        The group's name in an attribution (``com_offset``, ``lag``, ...).
    fields : tuple of str
        Its options (attribute names) in ``section``.
    help : str
    section : str
        The scenario section that holds them (``faults``; ``robot`` for the floor's μ,
        ``simulation`` for the planner's k error).
    switch : str
        The option that turns the group on ("": any of ``fields`` off its default). A push is
        no fault while ``push_impulse`` is 0, whatever its time.
    lowered : bool
        A fault only below :data:`MODEL_MU` (the floor's μ: a higher one is no fault).
    """

    name: str
    fields: tuple[str, ...]
    help: str
    section: str = "faults"
    switch: str = ""
    lowered: bool = False

    def active(self, scenario: Any) -> bool:
        """The group's fault is present in ``scenario`` (a :class:`~sphere_rotors.simulation.
        scenario.Scenario`; not imported: it imports this module)."""
        opts = getattr(scenario, self.section)
        defaults = {o.attr: o.default for o in options_of(type(opts))}
        if self.lowered:
            (f,) = self.fields
            value = getattr(opts, f)
            return value is not None and value < MODEL_MU
        names = (self.switch,) if self.switch else self.fields
        return any(getattr(opts, n) != defaults[n] for n in names)

    def removed(self, scenario: Any) -> Any:
        """``scenario`` with this group's options at their defaults (everything else, the
        scenario's name and so its noise seed included, unchanged)."""
        opts = getattr(scenario, self.section)
        defaults = {o.attr: o.default for o in options_of(type(opts))}
        changed = replace(opts, **{f: defaults[f] for f in self.fields})
        return replace(scenario, **{self.section: changed})

    def level(self, scenario: Any, R: float) -> str:
        """The group's level in ``scenario``, short (``3.6 mm``, ``23 ms``, ``μ 0.5``); ``R``
        is the plant's radius [m] (an offset is a fraction of it)."""
        o = getattr(scenario, self.section)
        if self.name == "com_offset":
            d = math.sqrt(sum(getattr(o, f) ** 2 for f in self.fields)) * R
            return f"{d * 1e3:.2g} mm"
        if self.name == "sensors":
            return f"attitude {o.attitude_noise / _DEG:.2g}°"
        defaults = {p.attr: p for p in options_of(type(o))}
        names = (self.switch,) if self.switch else self.fields
        parts = [_short(n, getattr(o, n), defaults[n].unit) for n in names
                 if getattr(o, n) != defaults[n].default]  # fmt: skip
        return ", ".join(parts)


def _short(name: str, value: Any, unit: str) -> str:
    """``name value`` in the units one reads (ms, mm, degrees)."""
    if isinstance(value, float):
        scale, shown = {"s": (1e3, "ms"), "m": (1e3, "mm"), "rad": (1 / _DEG, "°"),
                        "rad/s": (1 / _DEG, "°/s")}.get(unit, (1.0, unit))  # fmt: skip
        return f"{name} {value * scale:.3g}{' ' if shown and shown != '°' else ''}{shown}"
    return f"{name} {value}"


#: The faults a counterfactual attribution removes one at a time, in the order it tries them
#: (issue 34): each is every option of one physical cause, set back to its default together.
FAULT_GROUPS: tuple[FaultGroup, ...] = (
    FaultGroup("com_offset", ("com_offset_x", "com_offset_y", "com_offset_z"),
               "the centre-of-mass offset (unknown to the planner)"),
    FaultGroup("model", ("plant_k_scale", "plant_c_scale", "plant_R_scale", "plant_mass_scale"),
               "the plant's k, c, R and mass errors"),
    FaultGroup("planner_k", ("planner_k_scale",), "the planner's k error", section="simulation"),
    FaultGroup("weak_pair", ("weak_pair", "weak_force", "weak_speed"), "a weak rotor pair",
               switch="weak_pair"),
    FaultGroup("servo", ("servo_bandwidth",), "the rotor servo's bandwidth"),
    FaultGroup("speed_scale", ("speed_scale_x", "speed_scale_y"), "the rotor speed errors"),
    FaultGroup("command_noise", ("command_noise",), "the rotor command noise"),
    FaultGroup("lag", ("actuator_lag",), "the actuator lag"),
    FaultGroup("push", ("push_impulse", "push_time", "push_bearing", "push_duration",
                        "push_count", "push_interval"), "the pushes", switch="push_impulse"),
    FaultGroup("patch", ("patch_friction", "patch_radius", "patch_at"), "the floor patch",
               switch="patch_friction"),
    FaultGroup("friction", ("mu",), f"a floor below the model's μ {MODEL_MU:g}",
               section="robot", lowered=True),
    FaultGroup("estimate", RAW_ESTIMATE_FIELDS, "the raw estimate's noise and delay"),
    # Removed, the loop reads MuJoCo's true state (the raw path without noise): the sensors'
    # levels then do not act, and the verdict has no estimate margin.
    FaultGroup("sensors", ("estimator", "attitude_noise", "attitude_rate", "attitude_delay",
                           "gyro_noise", "gyro_bias", "gyro_bias_walk", "gyro_rate", "xy_noise",
                           "xy_rate", "xy_delay"), "the sensors and the filter",
               switch="estimator"),
)  # fmt: skip
