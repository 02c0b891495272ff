"""The sensors sampled online, step by step, as a closed loop steps its plant.

:func:`~sphere_rotors.estimation.sensors.measure` draws a whole run's measurements from a known
trajectory; a closed loop knows the true state only up to now. :class:`SensorStream` takes the
true orientation and centre at each of the loop's (or the simulator's) steps and returns the
:class:`~sphere_rotors.estimation.estimator.Reading` objects that *arrive* by then, for
``Estimator.update(readings, t)``:

- each sensor samples at the first step at or after its next due time (every ``1/rate``
  seconds from the start), stamped with that step's time (the truth is known at steps only);
- the gyro gives the mean body rate since its last sample, ``log(R_prevᵀ R) / Δt``, plus its
  bias (uniform within ±``bias`` at the start, walking with ``bias_walk``) and white noise of the
  spec's std per sample, with no delay (it steps the filter);
- an attitude or position sample arrives ``delay`` after its stamp, and is handed over once the
  gyro has covered its stamp (the filter takes no measurement from its future).

Seeded: the same seed and the same true steps give the same readings, bit for bit.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..planning.params import ParameterError, check_finite
from .estimator import Reading
from .sensors import SensorSuite

#: Two times closer than this are the same [s].
_EPS = 1e-9


class SensorStream:
    """The readings of ``suite``'s sensors along a trajectory given step by step.

    Parameters
    ----------
    suite : SensorSuite
    seed : int
        Seed of the noise; every sensor draws from its own child sequence.
    t0 : float
        Start time [s]: every sensor's first sample is due then (the first call's time).
    """

    def __init__(self, suite: SensorSuite, seed: int, t0: float = 0.0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
        self.suite = suite
        seqs = np.random.SeedSequence(int(seed)).spawn(2 + len(suite.attitude))
        self._rng_gyro, self._rng_pos = (np.random.default_rng(s) for s in seqs[:2])
        self._rng_att = [np.random.default_rng(s) for s in seqs[2:]]
        g = suite.gyro
        #: The gyro's true bias now [rad/s] (for checking an estimate against).
        self.bias = self._rng_gyro.uniform(-g.bias, g.bias, 3)
        t0 = check_finite("t0", t0)
        self._due = {"gyro": t0, "position": t0}
        self._due |= {f"attitude{i}": t0 for i in range(len(suite.attitude))}
        self._last: tuple[float, NDArray[np.float64]] | None = None  # the gyro's last sample
        self._pending: list[tuple[float, float, int, Reading]] = []  # (arrival, stamp, n, r)
        self._count = 0
        self._t: float | None = None

    def sample(self, t: float, rotation: ArrayLike,
               position: ArrayLike) -> list[Reading]:  # fmt: skip
        """The readings that arrive by ``t``, given the true orientation ``[n1 | n2 | n3]`` and
        centre (x, y) at ``t`` (the steps' times must increase): the gyro's first, then the
        corrections in the order of their arrival."""
        t = check_finite("t", t)
        if self._t is not None and t <= self._t:
            raise ParameterError(f"t = {t} must be after the previous step's {self._t}")
        self._t = t
        rot = np.asarray(rotation, dtype=float)
        xy = np.asarray(position, dtype=float)
        if rot.shape != (3, 3) or xy.shape != (2,) or not (np.isfinite(rot).all()
                                                          and np.isfinite(xy).all()):  # fmt: skip
            raise ParameterError("rotation (3, 3) and position (2,) must be finite")
        out = []
        g = self.suite.gyro
        if t >= self._due["gyro"] - _EPS:
            self._due["gyro"] = self._next("gyro", t, g.rate)
            if self._last is None:
                self._last = (t, rot)  # the first sample starts the first interval
            else:
                t_prev, r_prev = self._last
                h = t - t_prev
                true = Rotation.from_matrix(r_prev.T @ rot).as_rotvec() / h
                # The bias walks by bias_walk·√h over the interval.
                self.bias = self.bias + self._rng_gyro.normal(0.0, g.bias_walk * math.sqrt(h), 3)
                rate = true + self.bias + self._rng_gyro.normal(0.0, g.noise, 3)
                out.append(Reading("gyro", t, rate))
                self._last = (t, rot)
        for i, spec in enumerate(self.suite.attitude):
            key = f"attitude{i}"
            if t >= self._due[key] - _EPS:
                self._due[key] = self._next(key, t, spec.rate)
                eps = self._rng_att[i].normal(0.0, spec.noise, 3)
                value = Rotation.from_rotvec(eps).as_matrix() @ rot
                self._queue(t + spec.delay, Reading("attitude", t, value, i))
        p = self.suite.position
        if p is not None and t >= self._due["position"] - _EPS:
            self._due["position"] = self._next("position", t, p.rate)
            self._queue(
                t + p.delay, Reading("position", t, xy + self._rng_pos.normal(0, p.noise, 2))
            )
        covered = -math.inf if self._last is None else self._last[0]
        held = []
        while self._pending and self._pending[0][0] <= t + _EPS:
            item = heapq.heappop(self._pending)
            if item[1] <= covered + _EPS:
                out.append(item[3])
            else:  # arrived, but stamped after the gyro's last sample: a later step
                held.append(item)
        for item in held:
            heapq.heappush(self._pending, item)
        return out

    @property
    def next_time(self) -> float:
        """The earliest time a call can sample a sensor or hand over a reading [s] (a caller
        stepping faster than the sensors need not call before then)."""
        due = min(self._due.values())
        return min(due, self._pending[0][0]) if self._pending else due

    def _next(self, key: str, t: float, rate: float) -> float:
        """The next due time after ``t`` on the sensor's grid of period 1/rate."""
        due = self._due[key]
        n = max(1, math.floor((t - due) * rate + _EPS) + 1)
        return due + n / rate

    def _queue(self, arrival: float, reading: Reading) -> None:
        self._count += 1
        heapq.heappush(self._pending, (arrival, reading.stamp, self._count, reading))
