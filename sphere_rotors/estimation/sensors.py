"""Sensor models: the measurements a real robot's sensors would give along a true trajectory.

Pure numpy, seeded: the same truth, suite and seed give the same measurements, bit for bit.
Each sensor is a frozen options class (:class:`GyroSpec`, :class:`AttitudeSpec`,
:class:`PositionSpec`) whose construction checks every field (a negative noise, a rate ≤ 0, a
negative delay or a non-finite value is a :class:`~sphere_rotors.planning.params.ParameterError`,
a ``ValueError`` naming the field); :func:`measure` draws the measurements of a
:class:`SensorSuite` along a :class:`Truth` (a MuJoCo trace or a planned motion).

The published levels (issue 34; the project's notes on fault levels, gathered 2026-12-24):

- **fused IMU attitude**, CEVA (Hillcrest) BNO080/BNO085 datasheet, rotation vector:
  2.0° static, 3.5° dynamic rotation error; game rotation vector (no magnetometer):
  1.5° static, 2.5° dynamic (:data:`BNO085_STATIC`, ...);
- **MEMS gyro**, InvenSense MPU-6000/MPU-6050 product specification: total RMS rate noise
  0.05 °/s (digital low-pass filter at 100 Hz; 0.005 °/s/√Hz), a bias that drifts unless
  estimated, here ≤ 0.5 °/s per axis after calibration (:data:`MPU6050_NOISE`,
  :data:`GYRO_BIAS`);
- **motion capture** (marker-based, Vicon/OptiTrack class): 0.1-0.5° of attitude and
  0.2-1 mm of position (:data:`MOCAP_ATTITUDE`, :data:`MOCAP_POSITION`);
- **delay** of an estimate or a measurement: ≤ 20 ms (:data:`MAX_DELAY`).

Modelling choices (not from a datasheet, stated so that they can be judged):

- a datasheet's attitude figure is taken as the standard deviation **per axis** of a world-frame
  rotation-vector error (the error angle's RMS is then √3 × the figure: conservative), white at
  the sensor's output rate. A fused IMU's real error is partly correlated in time (it is itself a
  filter); a filter tuned for white noise reduces a slowly varying error by less than it reduces
  white noise, so the figures measured here are for the white part;
- the gyro gives one mean rate per sample interval (a delta-angle IMU: ``log(R_kᵀ R_{k+1}) /
  Δt``), plus its bias and white noise of the stated RMS per sample; the bias starts uniformly
  within ±``bias`` per axis and walks with density ``bias_walk``;
- every measurement carries the time it was sampled (its stamp); it reaches the filter
  ``delay`` later.

State order (ϑ, ϕ, ψ, x, y); rotations map shell-frame vectors to world vectors (the
project's ``[n1 | n2 | n3]``); quaternions (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from ..planning.orientation import matrix_from_quaternion
from ..planning.params import ParameterError
from ..planning.schema import Options, option

DEG = math.pi / 180.0
#: BNO080/BNO085 rotation vector (with magnetometer), datasheet rotation error [rad].
BNO085_STATIC, BNO085_DYNAMIC = 2.0 * DEG, 3.5 * DEG
#: BNO080/BNO085 game rotation vector (no magnetometer), datasheet rotation error [rad].
BNO085_GAME_STATIC, BNO085_GAME_DYNAMIC = 1.5 * DEG, 2.5 * DEG
#: MPU-6050 total RMS rate noise (100 Hz low-pass) [rad/s].
MPU6050_NOISE = 0.05 * DEG
#: Largest residual gyro bias per axis after a calibration [rad/s] (issue 34's level).
GYRO_BIAS = 0.5 * DEG
#: Motion capture attitude and position noise, (best, worst) [rad], [m].
MOCAP_ATTITUDE = (0.1 * DEG, 0.5 * DEG)
MOCAP_POSITION = (0.2e-3, 1e-3)
#: Largest measurement delay of issue 34 [s].
MAX_DELAY = 0.02


@dataclass(frozen=True)
class GyroSpec(Options):
    """A rate gyro on the shell (body axes), the filter's propagation input.

    Attributes
    ----------
    rate : float
        Sample rate [Hz].
    noise : float
        White noise of one sample, per axis (std) [rad/s].
    bias : float
        Largest initial bias per axis [rad/s]; :func:`measure` draws it uniformly within ±bias,
        and the filter takes that as its prior (std bias/√3).
    bias_walk : float
        Density of the bias random walk [rad/s/√s]; the default moves the bias by about
        0.04 °/s a minute (a modelling choice, more than an MPU-6050's in-run stability).
    """

    rate: float = option(200.0, gt=0.0, le=1e5, unit="Hz", help="sample rate")
    noise: float = option(MPU6050_NOISE, ge=0.0, le=1.0, unit="rad/s",
                          help="white noise of one sample (std, per axis)")  # fmt: skip
    bias: float = option(GYRO_BIAS, ge=0.0, le=1.0, unit="rad/s",
                         help="largest initial bias per axis")  # fmt: skip
    bias_walk: float = option(1e-4, ge=0.0, le=1.0, unit="rad/s/√s",
                              help="density of the bias random walk")  # fmt: skip

    @property
    def density(self) -> float:
        """The white noise as a density [rad/s/√Hz]: ``noise / √rate`` (the std of a mean
        over 1/rate of white noise of this density is ``noise``)."""
        return self.noise / math.sqrt(self.rate)


@dataclass(frozen=True)
class _StreamSpec(Options):
    """What every attitude and position sensor has: an output rate [Hz] and a delay from
    sampling to the filter [s]."""

    rate: float = option(100.0, gt=0.0, le=1e5, unit="Hz", help="output rate")
    delay: float = option(0.0, ge=0.0, le=1.0, unit="s", help="time from sampling to the filter")


@dataclass(frozen=True)
class AttitudeSpec(_StreamSpec):
    """An attitude sensor (a fused IMU's orientation, or motion capture's), with ``rate`` and
    ``delay``; ``noise`` is the std per axis of the world-frame rotation-vector error ε,
    ``R_m = exp([ε]×) R`` [rad]."""

    noise: float = option(BNO085_DYNAMIC, gt=0.0, le=0.5, unit="rad",
                          help="rotation-vector error (std, per axis)")  # fmt: skip


@dataclass(frozen=True)
class PositionSpec(_StreamSpec):
    """A position sensor of the shell's centre (x, y) (motion capture), with ``rate`` and
    ``delay``; ``noise`` is the std of each coordinate's error [m]."""

    noise: float = option(MOCAP_POSITION[1], gt=0.0, le=1.0, unit="m",
                          help="error of each coordinate (std)")  # fmt: skip


@dataclass(frozen=True)
class SensorSuite:
    """The robot's sensors: one gyro, any number of attitude sensors, at most one position
    sensor.

    Attributes
    ----------
    gyro : GyroSpec
    attitude : tuple of AttitudeSpec
        At least one: the gyro alone leaves the attitude unobservable.
    position : PositionSpec or None
        None: the position is only propagated (with the rolling constraint) from its start.
    """

    gyro: GyroSpec = GyroSpec()
    attitude: tuple[AttitudeSpec, ...] = (AttitudeSpec(),)
    position: PositionSpec | None = PositionSpec()

    def __post_init__(self) -> None:
        if not isinstance(self.gyro, GyroSpec):
            raise ParameterError(f"gyro must be a GyroSpec, got {self.gyro!r}")
        att = tuple(self.attitude)
        if not att or not all(isinstance(a, AttitudeSpec) for a in att):
            raise ParameterError("attitude must be one or more AttitudeSpec")
        if self.position is not None and not isinstance(self.position, PositionSpec):
            raise ParameterError(f"position must be a PositionSpec or None, got {self.position!r}")
        object.__setattr__(self, "attitude", att)


def fused_imu(*, magnetometer: bool = True, dynamic: bool = True, rate: float = 100.0,
              delay: float = 0.0) -> AttitudeSpec:  # fmt: skip
    """A BNO085's fused attitude at its datasheet level (:data:`BNO085_DYNAMIC`, ...)."""
    levels = {(True, True): BNO085_DYNAMIC, (True, False): BNO085_STATIC,
              (False, True): BNO085_GAME_DYNAMIC, (False, False): BNO085_GAME_STATIC}  # fmt: skip
    return AttitudeSpec(rate=rate, delay=delay, noise=levels[(magnetometer, dynamic)])


def issue_suite(*, delay: float = MAX_DELAY, mocap_attitude: float = MOCAP_ATTITUDE[1],
                mocap_position: float = MOCAP_POSITION[1], rate: float = 100.0) -> SensorSuite:  # fmt: skip
    """Issue 34's sensors at their worst levels: an MPU-6050-class gyro at 200 Hz (0.05 °/s,
    bias ≤ 0.5 °/s), a BNO085's dynamic attitude (3.5°) and motion capture (0.5°, 1 mm), both
    at ``rate`` and ``delay``."""
    return SensorSuite(
        gyro=GyroSpec(),
        attitude=(fused_imu(rate=rate, delay=delay),
                  AttitudeSpec(rate=rate, delay=delay, noise=mocap_attitude)),
        position=PositionSpec(rate=rate, delay=delay, noise=mocap_position),
    )  # fmt: skip


@dataclass(frozen=True)
class Truth:
    """A true trajectory of the shell: times, orientations and centre positions.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Strictly increasing times [s].
    rot : ndarray, shape (N, 3, 3)
        Orientation ``[n1 | n2 | n3]`` (shell frame to world).
    xy : ndarray, shape (N, 2)
        Centre position (x, y) [m].
    """

    t: NDArray[np.float64]
    rot: NDArray[np.float64]
    xy: NDArray[np.float64]

    def __post_init__(self) -> None:
        t, rot, xy = (np.asarray(a, dtype=float) for a in (self.t, self.rot, self.xy))
        n = t.shape[0] if t.ndim == 1 else -1
        if n < 2 or rot.shape != (n, 3, 3) or xy.shape != (n, 2):
            raise ParameterError(
                f"truth: t (N,), rot (N, 3, 3), xy (N, 2) with N ≥ 2, got {t.shape}, "
                f"{rot.shape}, {xy.shape}"
            )
        for name, a in (("t", t), ("rot", rot), ("xy", xy)):
            if not np.isfinite(a).all():
                raise ParameterError(f"truth {name} must be finite")
        if not (np.diff(t) > 0).all():
            raise ParameterError("truth t must be strictly increasing")
        for name, a in (("t", t), ("rot", rot), ("xy", xy)):
            object.__setattr__(self, name, a)

    @classmethod
    def from_quaternions(cls, t: ArrayLike, quat: ArrayLike, xy: ArrayLike) -> Truth:
        """From (w, x, y, z) quaternions (a MuJoCo trace's ``quat`` and ``pos[:, :2]``)."""
        return cls(np.asarray(t, float), matrix_from_quaternion(quat), np.asarray(xy, float))

    def with_rest(self, before: float, after: float) -> Truth:
        """The same motion with the robot at rest ``before`` its start and ``after`` its end
        (a robot waits while its estimator settles)."""
        if not (math.isfinite(before) and math.isfinite(after)) or min(before, after) < 0:
            raise ParameterError(f"rest times must be finite and ≥ 0, got {before}, {after}")
        dt = float(np.median(np.diff(self.t)))
        head = np.arange(round(before / dt), 0, -1) * -dt + self.t[0]
        tail = np.arange(1, round(after / dt) + 1) * dt + self.t[-1]
        n0, n1 = head.size, tail.size
        return Truth(np.concatenate([head, self.t, tail]),
                     np.concatenate([np.repeat(self.rot[:1], n0, 0), self.rot,
                                     np.repeat(self.rot[-1:], n1, 0)]),
                     np.concatenate([np.repeat(self.xy[:1], n0, 0), self.xy,
                                     np.repeat(self.xy[-1:], n1, 0)]))  # fmt: skip

    def at(self, times: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Orientations (slerp) and positions (linear) at ``times`` within the trajectory."""
        tq = np.asarray(times, dtype=float)
        rot = Slerp(self.t, Rotation.from_matrix(self.rot))(tq).as_matrix()
        xy = np.stack([np.interp(tq, self.t, self.xy[:, i]) for i in range(2)], -1)
        return np.asarray(rot, dtype=float), xy


@dataclass(frozen=True)
class GyroSamples:
    """Gyro samples: ``rate[k]`` is the measured mean body rate over ``[t[k], t[k+1]]``.

    Attributes
    ----------
    t : ndarray, shape (K + 1,)
    rate, true, bias : ndarray, shape (K, 3)
        Measured rate, true mean rate and the true bias during each interval [rad/s].
    """

    t: NDArray[np.float64]
    rate: NDArray[np.float64]
    true: NDArray[np.float64]
    bias: NDArray[np.float64]


@dataclass(frozen=True)
class Stream:
    """The samples of one attitude or position sensor.

    Attributes
    ----------
    stamp, arrival : ndarray, shape (M,)
        Sampling time, and the time the filter receives it (stamp + delay) [s].
    value, true : ndarray, shape (M, 3, 3) or (M, 2)
        Measured and true orientation, or (x, y).
    noise : float
        The sensor's noise (its spec's), for the filter's measurement model.
    """

    stamp: NDArray[np.float64]
    arrival: NDArray[np.float64]
    value: NDArray[np.float64]
    true: NDArray[np.float64]
    noise: float


@dataclass(frozen=True)
class Measurements:
    """What :func:`measure` drew: the gyro, each attitude sensor, the position sensor."""

    gyro: GyroSamples
    attitude: tuple[Stream, ...]
    position: Stream | None


def _noisy_rotations(rot: NDArray[np.float64], std: float,
                     rng: np.random.Generator) -> NDArray[np.float64]:  # fmt: skip
    eps = rng.normal(0.0, std, (rot.shape[0], 3))
    return np.asarray(Rotation.from_rotvec(eps).as_matrix() @ rot, dtype=float)


def _stream_times(t0: float, t1: float, rate: float, delay: float) -> NDArray[np.float64]:
    """Sample stamps from ``t0`` at ``rate`` whose arrival is at most ``t1``."""
    n = math.floor((t1 - delay - t0) * rate + 1e-9) + 1
    return t0 + np.arange(max(n, 0)) / rate


def measure(truth: Truth, suite: SensorSuite, seed: int) -> Measurements:
    """Draw the measurements of ``suite`` along ``truth`` (seeded; reproducible).

    Parameters
    ----------
    truth : Truth
    suite : SensorSuite
    seed : int
        Seed of the generator; every sensor draws from its own child sequence.

    Returns
    -------
    Measurements
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    g = suite.gyro
    seqs = np.random.SeedSequence(int(seed)).spawn(2 + len(suite.attitude))
    t0, t1 = float(truth.t[0]), float(truth.t[-1])
    # Gyro: mean body rate over each interval (a delta-angle IMU), bias, white noise.
    rng = np.random.default_rng(seqs[0])
    tg = t0 + np.arange(math.floor((t1 - t0) * g.rate + 1e-9) + 1) / g.rate
    rot, _ = truth.at(tg)
    rel = np.einsum("kji,kjl->kil", rot[:-1], rot[1:])  # R_kᵀ R_{k+1}
    true = Rotation.from_matrix(rel).as_rotvec() / np.diff(tg)[:, None]
    steps = rng.normal(0.0, g.bias_walk * math.sqrt(1.0 / g.rate), (true.shape[0], 3))
    bias = rng.uniform(-g.bias, g.bias, 3) + np.cumsum(steps, axis=0) - steps[0]
    rate = true + bias + rng.normal(0.0, g.noise, true.shape)
    gyro = GyroSamples(tg, rate, true, bias)
    streams = []
    for spec, seq in zip(suite.attitude, seqs[2:], strict=True):
        rng = np.random.default_rng(seq)
        stamp = _stream_times(t0, t1, spec.rate, spec.delay)
        r_true, _ = truth.at(stamp)
        streams.append(Stream(stamp, stamp + spec.delay, _noisy_rotations(r_true, spec.noise, rng),
                              r_true, spec.noise))  # fmt: skip
    position = None
    if suite.position is not None:
        p = suite.position
        rng = np.random.default_rng(seqs[1])
        stamp = _stream_times(t0, t1, p.rate, p.delay)
        _, xy = truth.at(stamp)
        position = Stream(stamp, stamp + p.delay, xy + rng.normal(0.0, p.noise, xy.shape), xy,
                          p.noise)  # fmt: skip
    return Measurements(gyro, tuple(streams), position)
