"""The closed loop's estimate from sensors and the filter (``[faults] estimator = "eskf"``).

:class:`FilteredPose` stands between the MuJoCo plant and the controller as a robot's sensors
and state estimator would: the true pose of every simulator step is handed to a
:class:`~sphere_rotors.estimation.online.SensorStream` (the ``[faults]`` sensor suite: a gyro
with bias, an attitude sensor, a position sensor, each at its own rate and delay), whose
readings feed an :class:`~sphere_rotors.estimation.estimator.Estimator` (the error-state filter
on SO(3) × R² with the gyro bias). The controller reads the filter's estimate, predicted to
its time, and the shell rate from the last gyro sample less the estimated bias.

Every estimate handed out is compared with the truth of that moment, so the run states the
estimator's accuracy (:meth:`FilteredPose.accuracy`: RMS and 99th percentile error angle and
distance, and the goal-test tolerance that follows). Seeded: the same seed and the same steps
give the same estimates, bit for bit. State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from ..estimation.eskf import FilterOptions, nees
from ..estimation.estimator import Estimator, Reading
from ..estimation.online import SensorStream
from ..estimation.run import AccuracyReport, accuracy_of, run_filter
from ..estimation.sensors import AttitudeSpec, GyroSpec, PositionSpec, SensorSuite, Truth, measure
from ..estimation.so3 import exp_so3, log_so3
from ..planning.orientation import (
    contact_angles_from_matrix,
    orientation_matrix,
    quaternion_from_matrix,
)
from ..planning.state import wrapped_difference
from .faults import Faults

#: Two times closer than this are the same [s] (the stream's own tolerance).
_EPS = 1e-9
#: The filter's history window beyond the largest sensor delay [s] (FilterOptions.history
#: must exceed every delay, else delayed readings are dropped).
_HISTORY_MARGIN = 0.1
#: The rest runs that give a goal test's margin (:func:`goal_margin`): this many seeds, each
#: this long after ``sensor_settle`` [s] (4 × 2 s: the p99 within 10 % of 8 × 4 s at the
#: default sensors, 1.1e-2 rad, in 1.5 s of CPU).
MARGIN_SEEDS, MARGIN_REST = 4, 2.0


def sensor_suite(faults: Faults) -> SensorSuite:
    """The sensor suite of ``faults``' ``[faults]`` sensor fields."""
    f = faults
    return SensorSuite(
        gyro=GyroSpec(rate=f.gyro_rate, noise=f.gyro_noise, bias=f.gyro_bias,
                      bias_walk=f.gyro_bias_walk),
        attitude=(AttitudeSpec(rate=f.attitude_rate, delay=f.attitude_delay,
                               noise=f.attitude_noise),),
        position=PositionSpec(rate=f.xy_rate, delay=f.xy_delay, noise=f.xy_noise),
    )  # fmt: skip


def filter_options(faults: Faults) -> FilterOptions:
    """The filter's options for ``faults``' sensors: its history covers the largest delay."""
    return FilterOptions(history=faults.sensor_delay + _HISTORY_MARGIN)


def goal_margin(faults: Faults, radius: float, goal: NDArray[np.float64]) -> float:
    """What a goal test on the filter's estimate adds to the true error, known before the run.

    The 99th percentile of the largest coordinate error |estimate − truth| (ϑ, ϕ, ψ, x, y; ϑ
    and ψ modulo 2π) of the filter at rest at ``goal``, over :data:`MARGIN_REST` seconds after
    ``sensor_settle``, in :data:`MARGIN_SEEDS` seeded runs of ``faults``' sensors (fixed seeds:
    the margin is a function of the sensor levels and the goal alone). A loop whose estimate is
    within ``tol`` of the goal leaves the truth within ``tol`` + this, 99 % of the time; the
    closed loop's verdict on the truth is judged at that sum
    (:attr:`~sphere_rotors.simulation.loop_result.FeedbackResult.verdict_tolerance`). At rest
    the heading is seen by the attitude sensor alone (rolling makes it observable from the
    positions), so the margin is the larger one of a run's. 0 on the raw path.
    """
    if faults.estimator != "eskf":
        return 0.0
    g = tuple(float(v) for v in np.asarray(goal, float))
    return _rest_margin(sensor_suite(faults), float(faults.sensor_settle), filter_options(faults),
                        float(radius), g)  # fmt: skip


@lru_cache(maxsize=64)
def _rest_margin(suite: SensorSuite, settle: float, options: FilterOptions, radius: float,
                 goal: tuple[float, ...]) -> float:  # fmt: skip
    rate = suite.gyro.rate
    t = np.arange(round((settle + MARGIN_REST) * rate) + 1) / rate
    rot = np.repeat(np.asarray(orientation_matrix(*goal[:3]), float)[None], t.size, 0)
    truth = Truth(t, rot, np.tile(goal[3:], (t.size, 1)))
    errors = []
    for seed in range(MARGIN_SEEDS):
        run = run_filter(measure(truth, suite, seed), suite, radius, options, position=goal[3:])
        keep = run.t >= settle - _EPS
        errors.append(np.abs(wrapped_difference(run.state[keep], goal)).max(axis=1))
    return float(np.percentile(np.concatenate(errors), 99.0))


class FilteredPose:
    """The sensors and the filter of one closed-loop run (module docstring).

    Parameters
    ----------
    faults : Faults
        With ``estimator = "eskf"``: its sensor fields give the suite.
    seed : int
        The run's seed (:meth:`Faults.noise_seed`); the sensors and the first readings draw
        from child sequences of their own, apart from the plant's command and estimate noise.
    radius : float
        The controller's shell radius (the rolling constraint of the filter's propagation).
    """

    def __init__(self, faults: Faults, seed: int, radius: float) -> None:
        self.faults = faults
        self.suite = sensor_suite(faults)
        self.options = filter_options(faults)
        self.radius = float(radius)
        # Spawn keys 0 and 1 are the plant's command and estimate generators (PlantRun).
        sensors, first = (np.random.SeedSequence(seed, spawn_key=(k,)) for k in (2, 3))
        self._stream_seed = int(sensors.generate_state(1)[0])
        self._first_rng = np.random.default_rng(first)
        self.stream: SensorStream | None = None
        self.estimator: Estimator | None = None
        self._gyro = np.zeros(3)
        # The encoders' mean speeds over the gyro's last sample interval (its reading is the mean
        # body rate over that interval: the momentum J ω + Jr h must pair the two over the same
        # window, or a 5 ms offset during an acceleration is a momentum error of J ω̇ × 2.5 ms).
        self._enc: tuple[float, NDArray[np.float64]] | None = None
        self._enc_speed: NDArray[np.float64] | None = None
        self._last = -math.inf  # the last time the sensors were handed the truth
        self._truth: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._ang: list[float] = []
        self._dist: list[float] = []
        self._nees: list[float] = []
        self._raw_ang: list[float] = []
        self._raw_dist: list[float] = []
        self._cpu, self._updates = 0.0, 0

    @property
    def started(self) -> bool:
        return self.estimator is not None

    def due(self, t: float) -> bool:
        """:meth:`observe` has something to do at simulator time ``t`` (a sensor is due, a
        reading arrives, or the time went back, which it refuses)."""
        return self.stream is None or t >= self.stream.next_time - _EPS or t < self._last - _EPS

    def start(self, t: float, rotation: NDArray[np.float64], xy: NDArray[np.float64],
              angles: NDArray[np.float64] | None = None) -> None:  # fmt: skip
        """Start the sensors and the filter with the robot at rest at ``(rotation, xy)`` at
        time ``t``: the filter starts ``sensor_settle`` earlier from a first attitude and
        position reading (drawn at the sensors' noise), and runs over that rest sampled on the
        gyro's grid (the robot waits while its estimate settles; MuJoCo is not stepped)."""
        f = self.faults
        t0 = float(t) - f.sensor_settle
        self.stream = SensorStream(self.suite, self._stream_seed, t0=t0)
        rng = self._first_rng
        first = exp_so3(rng.normal(0.0, f.attitude_noise, 3)) @ rotation
        xy0 = np.asarray(xy, float) + rng.normal(0.0, f.xy_noise, 2)
        state = np.array([*contact_angles_from_matrix(first), *xy0])
        self.estimator = Estimator(self.suite, self.radius, t0=t0, state=state,
                                   options=self.options)  # fmt: skip
        self._truth.clear()
        self._last = -math.inf
        self._enc = self._enc_speed = None
        steps = math.floor(f.sensor_settle * f.gyro_rate - _EPS)
        for k in range(steps + 1):
            tk = t0 + k / f.gyro_rate
            if tk < t - _EPS:
                self.observe(tk, rotation, xy, angles)
        self.observe(float(t), rotation, xy, angles)

    def observe(self, t: float, rotation: NDArray[np.float64], xy: NDArray[np.float64],
                angles: NDArray[np.float64] | None = None) -> None:  # fmt: skip
        """Hand the true pose at simulator time ``t`` to the sensors (and the rotor pairs'
        encoder angles, read with the gyro); the readings that arrive update the filter (call
        at every step; a step before :attr:`next_time` does nothing)."""
        assert self.stream is not None and self.estimator is not None
        if t < self._last - _EPS:  # a plant state set back in time: the sensors cannot be
            raise ValueError(  # rewound (PlantRun.reset starts them again)
                f"simulator time {t:.9g} s is before the sensors' last {self._last:.9g} s"
            )
        if t < self.stream.next_time - _EPS or t <= self._last + _EPS:
            return
        self._last = t
        readings = self.stream.sample(t, rotation, xy)
        # The truth at each sampling time, for the raw readings' own error when they arrive.
        self._truth[t] = (np.array(rotation, float), np.array(xy, float))
        for r in readings:
            self._raw_error(r)
            if r.kind == "gyro":
                self._gyro = r.value
                if angles is not None:
                    a = np.asarray(angles, dtype=float)
                    if self._enc is not None and t > self._enc[0]:
                        self._enc_speed = (a - self._enc[1]) / (t - self._enc[0])
                    self._enc = (t, a.copy())
        if readings:
            cpu = time.process_time()
            self.estimator.update(readings, t)
            self._cpu += time.process_time() - cpu
            self._updates += 1
        horizon = t - self.faults.sensor_delay - 2 * _HISTORY_MARGIN
        for old in [s for s in self._truth if s < horizon]:
            del self._truth[old]

    def _raw_error(self, r: Reading) -> None:
        truth = self._truth.get(r.stamp)
        if truth is None or r.kind == "gyro":
            return
        if r.kind == "attitude":
            self._raw_ang.append(float(np.linalg.norm(log_so3(r.value @ truth[0].T))))
        else:
            self._raw_dist.append(float(np.linalg.norm(r.value - truth[1])))

    def estimate(self, t: float, rotation: NDArray[np.float64],
                 xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, float]:  # fmt: skip
        """The pose the controller sees at ``t`` (quaternion w, x, y, z; x; y): the filter's,
        predicted from its last gyro sample; compared with the truth ``(rotation, xy)``."""
        assert self.estimator is not None and self.stream is not None
        est = self.estimator.filter.predicted(t)
        rot, p = est.rotation, est.state[3:]
        self._ang.append(float(np.linalg.norm(log_so3(rotation @ rot.T))))
        self._dist.append(float(np.linalg.norm(np.asarray(xy) - p)))
        self._nees.append(nees(est, rotation, xy, self.stream.bias))
        return quaternion_from_matrix(rot), float(p[0]), float(p[1])

    def shell_rate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The estimated orientation ``[n1 | n2 | n3]`` and the shell's angular velocity in
        world axes, ``R̂ (ω_gyro − b̂)`` from the last gyro sample [rad/s]."""
        assert self.estimator is not None
        est = self.estimator.filter.estimate()
        return est.rotation, est.rotation @ (self._gyro - est.bias)

    def rotor_speeds(self) -> NDArray[np.float64] | None:
        """The rotor pairs' mean speeds over the gyro's last interval, from the encoder
        angles [rad/s] (None: no encoder angles handed in yet)."""
        return self._enc_speed

    def accuracy(self) -> AccuracyReport | None:
        """The estimates handed out so far against the truth (None: none yet)."""
        if not self._ang or self.estimator is None or self.stream is None:
            return None
        bias = float(np.abs(self.stream.bias - self.estimator.filter.estimate().bias).max())
        return accuracy_of(self._ang, self._dist, raw_attitude=self._raw_ang,
                           raw_position=self._raw_dist, bias_error=bias, nees_values=self._nees,
                           step_cpu=self._cpu / max(self._updates, 1))  # fmt: skip
