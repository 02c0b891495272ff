"""An error-state Kalman filter on SO(3) × R² with the gyro bias as a state.

Nominal state: the orientation ``R`` (shell frame to world, the project's ``[n1 | n2 | n3]``),
the centre ``p = (x, y)`` and the gyro bias ``b`` (body axes). Error state (8):
``e = (η, δp, δb)`` with ``R = exp([η]×) R̂`` (η a world rotation vector, as in
:mod:`sphere_rotors.planning.feedback`: no chart, nothing singular at ϑ = ±π/2), ``p = p̂ + δp``,
``b = b̂ + δb``.

**Propagation** with a gyro sample ω_m (the mean body rate over the step h, bias b and white
noise n of density N): ``R̂⁺ = R̂ exp([ω̂]× h)``, ``ω̂ = ω_m − b̂``. The shell rolls without
slipping, so the centre moves with the world rate ``ω_w = R ω̂``: ``ṗ = r S ω_w``,
``S = ((0, 1, 0), (−1, 0, 0))`` (the reduced model's ``ẋ = R ωy, ẏ = −R ωx``,
:func:`~sphere_rotors.planning.model.pose_derivative`). For a constant body rate the world rate
is constant over the step (``exp([ω]× s) ω = ω``), so ``p̂⁺ = p̂ + r S R̂ ω̂ h`` is exact. To first
order the error obeys

.. math:: \\dot η = −R̂ (δb + n), \\qquad
          \\dot{δp} = r S (−[ω_w]_× η − R̂ (δb + n)) + w_s, \\qquad \\dot{δb} = w_b,

``w_s`` a slip (and radius error) noise, ``w_b`` the bias walk; without the rolling option the
centre is a random walk instead. **Updates**: an attitude measurement ``R_m = exp([ε]×) R``
gives the residual ``log(R_m R̂ᵀ) ≈ η + ε``, a position measurement ``p_m − p̂``; both are linear
in e (Joseph form), and the estimate is reset with ``R̂ ← exp([δη]×) R̂`` (reset Jacobian
``I − ½[δη]×`` on the attitude block).

**Delays**: every measurement carries its sampling stamp. The filter keeps ``history`` seconds
of gyro intervals, each with the state and covariance at its start and the measurements stamped
within it; a measurement stamped in the past is inserted in its interval (split at the stamp)
and the filter re-propagates from there to now with the stored gyro samples. This is exact
(the same as processing every measurement at its stamp in order), also for several sensors
with different delays arriving out of order. Older than the window, a measurement is dropped
and counted (:attr:`ErrorStateFilter.dropped`).

**Output** (:meth:`ErrorStateFilter.estimate`): the contact coordinates (ϑ, ϕ, ψ, x, y) of the
estimate (:func:`~sphere_rotors.planning.orientation.contact_angles_from_matrix`) and their
covariance, ``J P Jᵀ`` with ``∂(ϑ, ϕ, ψ)/∂η`` the first three rows of Montana's matrix
(4)-(5), :func:`~sphere_rotors.planning.model.montana_matrix` (``ẋ = A(x) ω`` for a world rate
ω is the same derivative).

Why not a library: the well-kept Kalman packages (filterpy, pykalman, simdkalman, stonesoup)
filter on vector spaces, and the attitude packages (ahrs) fuse accelerometer and magnetometer
into a quaternion without a position, a rolling constraint or delayed measurements; the error
state on SO(3) with the re-propagation above is about 200 lines here.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.model import montana_matrix
from ..planning.orientation import contact_angles_from_matrix
from ..planning.params import ParameterError, check_finite, check_positive
from ..planning.schema import Options, option
from .sensors import SensorSuite
from .so3 import exp_so3, hat, log_so3

_S = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
#: Two stamps closer than this are the same time [s].
_EPS = 1e-12
#: Error-state slices: attitude η, centre δp, gyro bias δb.
ATT, POS, BIAS = slice(0, 3), slice(3, 5), slice(5, 8)


@dataclass(frozen=True)
class FilterOptions(Options):
    """Options of the error-state filter.

    Attributes
    ----------
    rolling : bool
        Propagate the centre with the rolling constraint ``ṗ = r S R ω`` (the link between the
        rotation and the position); False makes it a random walk of density
        ``position_walk``.
    slip_noise : float
        With ``rolling``: density of the centre's velocity error (slip of the soft contact, a
        radius error) [m/√s].
    position_walk : float
        Without ``rolling``: density of the centre's random walk [m/√s] (about the top speed).
    history : float
        Window of past gyro intervals kept for delayed measurements [s]; it must exceed the
        largest delay.
    position_prior : float
        Std of the initial centre per coordinate when no position sensor gives it [m].
    """

    rolling: bool = option(True, help="propagate the centre with the rolling constraint")
    slip_noise: float = option(1e-3, ge=0.0, le=10.0, unit="m/√s",
                               help="velocity error density with rolling")  # fmt: skip
    position_walk: float = option(1.0, gt=0.0, le=100.0, unit="m/√s",
                                  help="centre random walk density without rolling")  # fmt: skip
    history: float = option(0.1, ge=0.0, le=10.0, unit="s",
                            help="window of intervals kept for delayed measurements")  # fmt: skip
    position_prior: float = option(1.0, gt=0.0, le=1e6, unit="m",
                                   help="initial centre std without a position sensor")  # fmt: skip


@dataclass(frozen=True)
class Estimate:
    """The filter's output at one time.

    Attributes
    ----------
    t : float
    state : ndarray, shape (5,)
        Contact coordinates (ϑ, ϕ, ψ, x, y); ϑ, ψ unwrapped along the run.
    covariance : ndarray, shape (5, 5)
        Their covariance (first order; singular where the chart is, ϕ = ±π/2).
    rotation : ndarray, shape (3, 3)
    bias : ndarray, shape (3,)
        Gyro bias estimate [rad/s].
    error_covariance : ndarray, shape (8, 8)
        Covariance of the error state (η, δp, δb).
    """

    t: float
    state: NDArray[np.float64]
    covariance: NDArray[np.float64]
    rotation: NDArray[np.float64]
    bias: NDArray[np.float64]
    error_covariance: NDArray[np.float64]


@dataclass
class _Nominal:
    rot: NDArray[np.float64]
    p: NDArray[np.float64]
    b: NDArray[np.float64]
    cov: NDArray[np.float64]

    def copy(self) -> _Nominal:
        return _Nominal(self.rot.copy(), self.p.copy(), self.b.copy(), self.cov.copy())


@dataclass
class _Interval:
    """A gyro interval [t0, t1] (t1 None: the open one at the filter's time), the state at its
    start and the measurements stamped within it, sorted by stamp."""

    t0: float
    start: _Nominal
    rate: NDArray[np.float64] | None = None
    t1: float | None = None
    measurements: list[tuple[float, int, str, NDArray[np.float64], float]] = field(
        default_factory=list
    )


def _finite(name: str, value: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ParameterError(f"{name} must be finite, got {a.tolist()}")
    return a


class ErrorStateFilter:
    """The error-state Kalman filter (module docstring), stepped by the gyro.

    Parameters
    ----------
    suite : SensorSuite
        The sensors' specs (their noise is the filter's model).
    radius : float
        Shell radius r of the rolling constraint [m] (the planner's ``RobotParams.R``).
    options : FilterOptions
    t0 : float
        Start time [s].
    rotation : array_like, shape (3, 3)
        Initial orientation (e.g. the first attitude measurement at rest).
    position : array_like, shape (2,)
        Initial centre.
    rotation_std, position_std : float
        Std of the initial orientation per axis [rad] and centre per coordinate [m].
    """

    def __init__(self, suite: SensorSuite, radius: float, options: FilterOptions, *,
                 t0: float, rotation: ArrayLike, position: ArrayLike,
                 rotation_std: float, position_std: float) -> None:  # fmt: skip
        self.suite, self.options = suite, options
        self.radius = check_positive("radius", radius)
        rot = _finite("rotation", rotation, (3, 3))
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ParameterError("rotation must be a rotation matrix")
        cov = np.zeros((8, 8))
        cov[ATT, ATT] = np.eye(3) * check_positive("rotation_std", rotation_std) ** 2
        cov[POS, POS] = np.eye(2) * check_positive("position_std", position_std) ** 2
        # The bias prior: uniform within ±bias (variance bias²/3), floored so P stays regular.
        cov[BIAS, BIAS] = np.eye(3) * max(suite.gyro.bias**2 / 3.0, 1e-12)
        start = _Nominal(rot.copy(), _finite("position", position, (2,)).copy(), np.zeros(3), cov)
        self._now = _Interval(check_finite("t0", t0), start)
        self._state = start.copy()
        self._past: deque[_Interval] = deque()
        self._reference = contact_angles_from_matrix(rot)
        self.dropped = 0
        self.replays = 0
        self._received = 0
        #: (stamp, kind, NIS) of every measurement when first applied: χ² with 3 (attitude) or
        #: 2 (position) degrees of freedom for a consistent filter.
        self.innovations: list[tuple[float, str, float]] = []
        self._watch: tuple | None = None

    # -- the filter's time and state

    @property
    def time(self) -> float:
        return self._now.t0

    def estimate(self) -> Estimate:
        """The current estimate in the contact coordinates, with its covariance."""
        return self._output(self._state, self.time)

    def predicted(self, t: float) -> Estimate:
        """The estimate at ``t`` ≥ the filter's time, propagated with the last gyro rate (held)
        and without changing the filter: the state a controller acts on between gyro samples."""
        t = check_finite("t", t)
        if t < self.time - _EPS:
            raise ParameterError(f"t = {t} is before the filter's time {self.time}")
        if t <= self.time + _EPS or not self._past:
            return self.estimate()
        s = self._state.copy()
        rate = self._past[-1].rate
        assert rate is not None
        self._predict(s, rate, t - self.time)
        return self._output(s, t)

    def _output(self, s: _Nominal, t: float) -> Estimate:
        angles = contact_angles_from_matrix(s.rot, reference=self._reference)
        self._reference = angles
        x = np.array([*angles, *s.p])
        jac = np.zeros((5, 8))
        jac[:3, ATT] = montana_matrix(x, self.radius)[:3]
        jac[3:, POS] = np.eye(2)
        return Estimate(t, x, jac @ s.cov @ jac.T, s.rot.copy(), s.b.copy(), s.cov.copy())

    # -- inputs

    def propagate(self, t1: float, rate: ArrayLike) -> None:
        """Advance to ``t1`` with the gyro's mean body rate ``rate`` (3,) over the interval."""
        t1 = check_finite("t1", t1)
        w = _finite("rate", rate, (3,))
        if t1 <= self.time + _EPS:
            raise ParameterError(f"t1 = {t1} must be after the filter's time {self.time}")
        iv = self._now
        iv.rate, iv.t1 = w, t1
        self._past.append(iv)
        self._now = _Interval(t1, self._run(iv))
        self._state = self._now.start.copy()
        while (
            self._past
            and self._past[0].t1 is not None
            and (self._past[0].t1 < t1 - self.options.history - _EPS)
        ):
            self._past.popleft()

    def update_attitude(self, stamp: float, rotation: ArrayLike, noise: float) -> None:
        """An attitude measurement sampled at ``stamp`` (≤ the filter's time), std ``noise``
        per axis [rad]."""
        rot = _finite("rotation", rotation, (3, 3))
        self._measurement(stamp, "attitude", rot, check_positive("noise", noise))

    def update_position(self, stamp: float, position: ArrayLike, noise: float) -> None:
        """A centre measurement (x, y) sampled at ``stamp``, std ``noise`` per coordinate [m]."""
        xy = _finite("position", position, (2,))
        self._measurement(stamp, "position", xy, check_positive("noise", noise))

    # -- internals

    def _measurement(self, stamp: float, kind: str, value: NDArray, noise: float) -> None:
        stamp = check_finite("stamp", stamp)
        if stamp > self.time + _EPS:
            raise ParameterError(f"stamp {stamp} is after the filter's time {self.time}")
        # Arrival order breaks ties between equal stamps (a running count: pruning the window
        # must not reorder the measurements still in it).
        self._received += 1
        item = (stamp, self._received, kind, value, noise)
        if stamp >= self.time - _EPS:  # now: no re-propagation
            self._now.measurements.append(item)
            self.innovations.append((stamp, kind, self._update(self._state, kind, value, noise)))
            return
        starts = [iv.t0 for iv in self._past]
        i = bisect.bisect_right(starts, stamp + _EPS) - 1
        if i < 0:
            self.dropped += 1
            return
        bisect.insort(self._past[i].measurements, item, key=lambda m: (m[0], m[1]))
        self.replays += 1
        self._watch = item
        for j in range(i, len(self._past)):
            nxt = self._past[j + 1] if j + 1 < len(self._past) else self._now
            nxt.start = self._run(self._past[j])
        self._watch = None
        state = self._now.start.copy()
        for m in self._now.measurements:
            self._update(state, m[2], m[3], m[4])
        self._state = state

    def _run(self, iv: _Interval) -> _Nominal:
        """The state at the end of a closed interval, from its start and its measurements."""
        assert iv.rate is not None and iv.t1 is not None
        s, cur = iv.start.copy(), iv.t0
        for m in iv.measurements:
            stamp, _, kind, value, noise = m
            if stamp > cur + _EPS:
                self._predict(s, iv.rate, stamp - cur)
                cur = stamp
            nis = self._update(s, kind, value, noise)
            if m is self._watch:
                self.innovations.append((stamp, kind, nis))
        if iv.t1 > cur + _EPS:
            self._predict(s, iv.rate, iv.t1 - cur)
        return s

    def _predict(self, s: _Nominal, rate: NDArray[np.float64], h: float) -> None:
        o, g, r = self.options, self.suite.gyro, self.radius
        w = rate - s.b
        ww = s.rot @ w
        f = np.eye(8)
        f[ATT, BIAS] = -s.rot * h
        q = np.zeros((8, 8))
        gn = np.zeros((8, 3))
        gn[ATT] = -s.rot * h
        if o.rolling:
            s.p = s.p + r * (_S @ ww) * h
            f[POS, ATT] = -r * _S @ hat(ww) * h
            f[POS, BIAS] = -r * _S @ s.rot * h
            gn[POS] = -r * _S @ s.rot * h
            q[POS, POS] = np.eye(2) * o.slip_noise**2 * h
        else:
            q[POS, POS] = np.eye(2) * o.position_walk**2 * h
        # Mean white noise of density N over h has covariance N²/h.
        q += gn @ gn.T * (g.density**2 / h)
        q[BIAS, BIAS] += np.eye(3) * g.bias_walk**2 * h
        s.rot = s.rot @ exp_so3(w * h)
        s.cov = f @ s.cov @ f.T + q

    @staticmethod
    def _update(s: _Nominal, kind: str, value: NDArray, noise: float) -> float:
        """Apply one measurement to ``s``; returns its NIS ``νᵀ S⁻¹ ν``."""
        if kind == "attitude":
            resid, rows = log_so3(value @ s.rot.T), ATT
        else:
            resid, rows = value - s.p, POS
        m = resid.shape[0]
        hm = np.zeros((m, 8))
        hm[:, rows] = np.eye(m)
        pht = s.cov[:, rows]
        inn = s.cov[rows, rows] + np.eye(m) * noise**2
        gain = np.linalg.solve(inn, pht.T).T
        d = gain @ resid
        ikh = np.eye(8) - gain @ hm
        cov = ikh @ s.cov @ ikh.T + gain @ gain.T * noise**2
        reset = np.eye(8)
        reset[ATT, ATT] -= 0.5 * hat(d[ATT])
        s.cov = reset @ cov @ reset.T
        s.rot = exp_so3(d[ATT]) @ s.rot
        s.p = s.p + d[POS]
        s.b = s.b + d[BIAS]
        return float(resid @ np.linalg.solve(inn, resid))


def nees(est: Estimate, rotation: ArrayLike, position: ArrayLike, bias: ArrayLike) -> float:
    """Normalised estimation error squared ``eᵀ P⁻¹ e`` of the error state against the truth
    (``η = log(R R̂ᵀ)``, ``δp``, ``δb``); χ² with 8 degrees of freedom for a consistent filter."""
    e = np.concatenate([log_so3(np.asarray(rotation) @ est.rotation.T),
                        np.asarray(position) - est.state[3:], np.asarray(bias) - est.bias])  # fmt: skip
    return float(e @ np.linalg.solve(est.error_covariance, e))
