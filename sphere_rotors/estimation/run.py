"""Running the filter over recorded measurements, and its accuracy against the truth.

:func:`run_filter` feeds a :class:`~sphere_rotors.estimation.sensors.Measurements` record to an
:class:`~sphere_rotors.estimation.estimator.Estimator` as a robot would receive it: the gyro
steps the filter, and every attitude or position sample is handed over when it *arrives*
(stamp + delay), with its stamp. :func:`accuracy` compares the estimate with the truth and with
the raw measurements' own error.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..planning.orientation import contact_angles_from_matrix
from ..planning.params import ParameterError
from ..planning.results import Figure
from .eskf import Estimate, FilterOptions, nees
from .estimator import Estimator, Reading
from .sensors import Measurements, SensorSuite, Truth, measure

#: Arrival times closer than this to a gyro time count as arrived by then [s].
_EPS = 1e-9


@dataclass(frozen=True)
class FilterRun:
    """The filter's estimates at every gyro time (after the measurements that arrived by then).

    Attributes
    ----------
    t : ndarray, shape (K + 1,)
    state, covariance : ndarray, shape (K + 1, 5), (K + 1, 5, 5)
        Contact coordinates (ϑ, ϕ, ψ, x, y) and their covariance.
    rotation, bias, error_covariance : ndarray, shape (K + 1, 3, 3), (K + 1, 3), (K + 1, 8, 8)
    dropped : int
        Measurements older than the filter's history window.
    step_cpu : float
        Mean CPU time of one :meth:`~sphere_rotors.estimation.estimator.Estimator.update`: a
        gyro interval and the corrections that arrived in it (re-propagation of delayed ones
        included) [s].
    nis_attitude, nis_position : ndarray
        NIS of every attitude (χ² with 3 degrees of freedom) and position (2) measurement
        applied, in the order received.
    """

    t: NDArray[np.float64]
    state: NDArray[np.float64]
    covariance: NDArray[np.float64]
    rotation: NDArray[np.float64]
    bias: NDArray[np.float64]
    error_covariance: NDArray[np.float64]
    dropped: int
    step_cpu: float
    nis_attitude: NDArray[np.float64]
    nis_position: NDArray[np.float64]

    def at(self, i: int) -> Estimate:
        """The estimate at sample ``i``."""
        return Estimate(float(self.t[i]), self.state[i], self.covariance[i], self.rotation[i],
                        self.bias[i], self.error_covariance[i])  # fmt: skip


def run_filter(meas: Measurements, suite: SensorSuite, radius: float,
               options: FilterOptions | None = None, *,
               position: ArrayLike | None = None) -> FilterRun:  # fmt: skip
    """Filter ``meas`` (drawn for ``suite``) from its first gyro time.

    The filter starts from the first sample of the most accurate attitude sensor and of the
    position sensor (both stamped at the start, the robot at rest), which are then not used
    again. The noise model is ``suite``'s (a suite other than the one ``meas`` was drawn for
    is a mis-told filter).

    Parameters
    ----------
    meas : Measurements
    suite : SensorSuite
        The sensors' specs (the filter's noise model).
    radius : float
        Shell radius of the rolling constraint [m].
    options : FilterOptions, optional
    position : array_like, shape (2,), optional
        The initial centre when there is no position sensor (std ``options.position_prior``).
    """
    o = options if options is not None else FilterOptions()
    g = meas.gyro
    t0 = float(g.t[0])
    best = min(range(len(suite.attitude)), key=lambda i: suite.attitude[i].noise)
    first = meas.attitude[best]
    if abs(first.stamp[0] - t0) > _EPS:
        raise ParameterError("the first attitude sample must be stamped at the first gyro time")
    if meas.position is not None:
        p0 = meas.position.value[0]
    elif position is not None:
        p0 = np.asarray(position, dtype=float)
    else:
        raise ParameterError("position: the start is needed when there is no position sensor")
    x0 = np.array([*contact_angles_from_matrix(first.value[0]), *p0])
    # The initial std's are the specs' (Estimator's defaults).
    est = Estimator(suite, radius, t0=t0, state=x0, options=o)
    events: list[tuple[float, int, Reading]] = []
    for s, stream in enumerate(meas.attitude):
        for j in range(1 if s == best else 0, stream.stamp.size):
            events.append((stream.arrival[j], s, Reading("attitude", stream.stamp[j],
                                                         stream.value[j], s)))  # fmt: skip
    if meas.position is not None:
        ps = meas.position
        for j in range(1, ps.stamp.size):
            events.append((ps.arrival[j], -1, Reading("position", ps.stamp[j], ps.value[j])))
    events.sort(key=lambda e: (e[0], e[2].stamp, e[1]))
    n = g.t.size
    out = [est.filter.estimate()]
    cpu, e = 0.0, 0
    for k in range(n - 1):
        t1 = float(g.t[k + 1])
        batch = [Reading("gyro", t1, g.rate[k])]
        while e < len(events) and events[e][0] <= t1 + _EPS:
            r = events[e][2]
            # An arrival within _EPS after t1 is applied at t1 (its stamp no later).
            batch.append(Reading(r.kind, min(r.stamp, t1), r.value, r.sensor))
            e += 1
        c0 = time.process_time()
        out.append(est.update(batch, t1))
        cpu += time.process_time() - c0
    filt = est.filter
    return FilterRun(
        t=np.array([x.t for x in out]), state=np.array([x.state for x in out]),
        covariance=np.array([x.covariance for x in out]),
        rotation=np.array([x.rotation for x in out]), bias=np.array([x.bias for x in out]),
        error_covariance=np.array([x.error_covariance for x in out]), dropped=filt.dropped,
        step_cpu=cpu / max(n - 1, 1),
        nis_attitude=np.array([v for _, k, v in filt.innovations if k == "attitude"]),
        nis_position=np.array([v for _, k, v in filt.innovations if k == "position"]),
    )  # fmt: skip


@dataclass(frozen=True)
class Accuracy:
    """The estimate against the truth, and the raw measurements' own error.

    Attributes
    ----------
    attitude_rms, attitude_max : float
        RMS and largest angle of the error rotation ``R R̂ᵀ`` [rad].
    position_rms, position_max : float
        RMS and largest distance |p − p̂| [m].
    bias_error : float
        Largest per-axis bias error at the end [rad/s].
    bias_std : float
        The filter's own largest per-axis bias std at the end [rad/s].
    raw_attitude_rms : tuple of float
        Each attitude sensor's RMS error angle [rad].
    raw_position_rms : float or None
        The position sensor's RMS error distance [m].
    nees : ndarray, shape (K + 1,)
        NEES of the error state at every sample (:func:`~sphere_rotors.estimation.eskf.nees`).
    """

    attitude_rms: float
    attitude_max: float
    position_rms: float
    position_max: float
    bias_error: float
    bias_std: float
    raw_attitude_rms: tuple[float, ...]
    raw_position_rms: float | None
    nees: NDArray[np.float64]


def _angles(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles of ``a_i b_iᵀ`` [rad]."""
    rel = np.einsum("nij,nkj->nik", a, b)
    return np.asarray(np.linalg.norm(Rotation.from_matrix(rel).as_rotvec(), axis=-1), float)


def accuracy(run: FilterRun, truth: Truth, meas: Measurements, *, after: float = 0.0) -> Accuracy:
    """The accuracy of ``run`` against ``truth`` over the samples from ``after`` seconds on
    (the raw errors over the whole run)."""
    rot, xy = truth.at(run.t)
    bias = np.concatenate([meas.gyro.bias[:1], meas.gyro.bias])  # bias[k] holds up to t[k + 1]
    keep = run.t >= run.t[0] + after
    ang = _angles(rot, run.rotation)[keep]
    dist = np.linalg.norm(xy - run.state[:, 3:], axis=-1)[keep]
    nees_all = np.array([nees(run.at(i), rot[i], xy[i], bias[i]) for i in range(run.t.size)])
    raw_p = None
    if meas.position is not None:
        ps = meas.position
        raw_p = float(np.sqrt(np.mean(np.sum((ps.value - ps.true) ** 2, axis=-1))))
    return Accuracy(
        attitude_rms=float(np.sqrt(np.mean(ang**2))), attitude_max=float(ang.max()),
        position_rms=float(np.sqrt(np.mean(dist**2))), position_max=float(dist.max()),
        bias_error=float(np.abs(bias[-1] - run.bias[-1]).max()),
        bias_std=float(np.sqrt(np.diag(run.error_covariance[-1])[5:]).max()),
        raw_attitude_rms=tuple(float(np.sqrt(np.mean(_angles(s.value, s.true) ** 2)))
                               for s in meas.attitude),
        raw_position_rms=raw_p, nees=nees_all,
    )  # fmt: skip


@dataclass(frozen=True)
class AccuracyReport:
    """The estimator's accuracy at one sensor suite's levels over seeded runs on one truth:
    the figures a closed loop's goal tolerance follows from.

    Attributes
    ----------
    runs : int
    attitude_rms, position_rms : float
        RMS over every run and sample (from ``after`` on) of the error angle [rad] and distance
        [m] of the estimate against the truth.
    attitude_p99, position_p99 : float
        Their 99th percentiles.
    raw_attitude_rms : float
        The most accurate attitude sensor's own RMS error angle [rad].
    raw_position_rms : float or None
        The position sensor's RMS error distance [m].
    bias_error : float
        Largest per-axis bias error at the end, over the runs [rad/s].
    nees_mean : float
        Mean NEES of the 8-dimensional error state over runs and samples (8 for a consistent
        filter).
    step_cpu : float
        Mean CPU time of one estimator update [s].
    attitude_errors, position_errors : ndarray
        Every sample's error angle [rad] and distance [m], runs one after the other.
    """

    runs: int
    attitude_rms: float
    position_rms: float
    attitude_p99: float
    position_p99: float
    raw_attitude_rms: float
    raw_position_rms: float | None
    bias_error: float
    nees_mean: float
    step_cpu: float
    attitude_errors: NDArray[np.float64] = field(repr=False)
    position_errors: NDArray[np.float64] = field(repr=False)

    def tolerance(self, margin: float = 1.0) -> tuple[float, float]:
        """What the estimate adds to a goal test: the 99th percentiles of its error × ``margin``,
        as (attitude angle [rad], centre distance [m]). A goal test on the estimate within
        ``tol`` leaves the true state within ``tol`` + this 99 % of the time, so the verdict on
        the truth is judged at that sum; a ``tol`` below it is passed or failed by noise."""
        if not (margin > 0 and np.isfinite(margin)):
            raise ParameterError(f"margin must be positive and finite, got {margin!r}")
        return margin * self.attitude_p99, margin * self.position_p99

    @property
    def samples(self) -> int:
        return int(self.attitude_errors.size)

    #: The figures a result states (a closed loop's ``estimator``), JSON-ready; reproducible
    #: (``step_cpu``, a clock, is left out: a nested result's clock figures are not marked).
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("samples", "estimates", "estimates compared with the truth"),
        Figure("attitude_rms", "rad", "RMS error angle of the estimate"),
        Figure("attitude_p99", "rad", "99th percentile error angle"),
        Figure("position_rms", "m", "RMS error distance of the estimate"),
        Figure("position_p99", "m", "99th percentile error distance"),
        Figure("raw_attitude_rms", "rad", "the attitude sensor's own RMS error angle"),
        Figure("raw_position_rms", "m", "the position sensor's own RMS error distance",
               optional=True),
        Figure("bias_error", "rad/s", "largest per-axis gyro bias error at the end"),
        Figure("nees_mean", "1", "mean NEES of the 8-dimensional error state (8: consistent)"),
        Figure("tolerance", "rad, m", "what the estimate adds to a goal test (p99 angle, "
               "distance)", source="tolerance()"),
    )  # fmt: skip


def accuracy_of(attitude_errors: ArrayLike, position_errors: ArrayLike, *,
                raw_attitude: ArrayLike, raw_position: ArrayLike | None, bias_error: float,
                nees_values: ArrayLike, step_cpu: float, runs: int = 1) -> AccuracyReport:  # fmt: skip
    """An :class:`AccuracyReport` from errors gathered elsewhere (a closed loop's estimates
    against MuJoCo's truth): the error angles [rad] and distances [m] of the estimates, the
    raw readings' own error angles and distances, the bias error at the end, the NEES values."""
    a, d = np.asarray(attitude_errors, float), np.asarray(position_errors, float)
    if a.size == 0 or a.shape != d.shape:
        raise ParameterError("accuracy: at least one estimate, as many angles as distances")
    rms = lambda v: float(np.sqrt(np.mean(np.square(v)))) if np.size(v) else math.nan  # noqa: E731
    ne = np.asarray(nees_values, float)
    return AccuracyReport(
        runs=runs, attitude_rms=rms(a), position_rms=rms(d),
        attitude_p99=float(np.quantile(a, 0.99)), position_p99=float(np.quantile(d, 0.99)),
        raw_attitude_rms=rms(raw_attitude),
        raw_position_rms=None if raw_position is None else rms(raw_position),
        bias_error=float(bias_error), nees_mean=float(np.mean(ne)) if ne.size else math.nan,
        step_cpu=float(step_cpu), attitude_errors=a, position_errors=d,
    )  # fmt: skip


def estimator_accuracy(truth: Truth, suite: SensorSuite, radius: float, seeds: ArrayLike,
                       options: FilterOptions | None = None, *,
                       after: float = 0.0) -> AccuracyReport:  # fmt: skip
    """Run the estimator on ``truth`` with the measurements of ``suite`` drawn for each seed,
    and report its accuracy (:class:`AccuracyReport`) over the samples from ``after`` seconds
    after the start on (a robot waits at rest while its estimate settles)."""
    seeds = [int(s) for s in np.atleast_1d(np.asarray(seeds))]
    if not seeds:
        raise ParameterError("seeds: at least one is needed")
    ang, dist, ne = [], [], []
    raw_a, raw_p, bias, cpu = [], [], [], []
    for seed in seeds:
        meas = measure(truth, suite, seed)
        run = run_filter(meas, suite, radius, options, position=truth.xy[0])
        acc = accuracy(run, truth, meas, after=after)
        rot, xy = truth.at(run.t)
        keep = run.t >= run.t[0] + after
        ang.append(_angles(rot, run.rotation)[keep])
        dist.append(np.linalg.norm(xy - run.state[:, 3:], axis=-1)[keep])
        raw_a.append(min(acc.raw_attitude_rms))
        if acc.raw_position_rms is not None:
            raw_p.append(acc.raw_position_rms)
        bias.append(acc.bias_error)
        ne.append(acc.nees[keep])
        cpu.append(run.step_cpu)
    # Each run's raw RMS: their RMS is the raw RMS over runs of equal length.
    return accuracy_of(np.concatenate(ang), np.concatenate(dist), raw_attitude=raw_a,
                       raw_position=None if suite.position is None else raw_p,
                       bias_error=max(bias), nees_values=np.concatenate(ne),
                       step_cpu=float(np.mean(cpu)), runs=len(seeds))  # fmt: skip
