"""Running the filter over recorded measurements, and its accuracy against the truth.

:func:`run_filter` feeds a :class:`~sphere_rotors.estimation.sensors.Measurements` record to an
:class:`~sphere_rotors.estimation.eskf.ErrorStateFilter` as a robot would receive it: the gyro
steps the filter, and every attitude or position sample is handed over when it *arrives*
(stamp + delay), with its stamp. :func:`accuracy` compares the estimate with the truth and with
the raw measurements' own error.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..planning.params import ParameterError
from .eskf import ErrorStateFilter, Estimate, FilterOptions, nees
from .sensors import Measurements, SensorSuite, Truth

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
    propagate_cpu, update_cpu : float
        Mean CPU time of one gyro propagation and of one measurement update (re-propagation
        of a delayed one included) [s].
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
    propagate_cpu: float
    update_cpu: float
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
    again.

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
    best = min(range(len(meas.attitude)), key=lambda i: meas.attitude[i].noise)
    first = meas.attitude[best]
    if abs(first.stamp[0] - t0) > _EPS:
        raise ParameterError("the first attitude sample must be stamped at the first gyro time")
    if meas.position is not None:
        p0, p_std = meas.position.value[0], meas.position.noise
    elif position is not None:
        p0, p_std = np.asarray(position, dtype=float), o.position_prior
    else:
        raise ParameterError("position: the start is needed when there is no position sensor")
    filt = ErrorStateFilter(suite, radius, o, t0=t0, rotation=first.value[0], position=p0,
                            rotation_std=first.noise, position_std=p_std)  # fmt: skip
    events: list[tuple[float, float, int, str, NDArray[np.float64], float]] = []
    for s, stream in enumerate(meas.attitude):
        for j in range(1 if s == best else 0, stream.stamp.size):
            events.append((stream.arrival[j], stream.stamp[j], s, "attitude", stream.value[j],
                           stream.noise))  # fmt: skip
    if meas.position is not None:
        ps = meas.position
        for j in range(1, ps.stamp.size):
            events.append((ps.arrival[j], ps.stamp[j], -1, "position", ps.value[j], ps.noise))
    events.sort(key=lambda e: (e[0], e[1], e[2]))
    n = g.t.size
    out = [filt.estimate()]
    cpu_p = cpu_u = 0.0
    nu, e = 0, 0
    for k in range(n - 1):
        c0 = time.process_time()
        filt.propagate(float(g.t[k + 1]), g.rate[k])
        c1 = time.process_time()
        cpu_p += c1 - c0
        while e < len(events) and events[e][0] <= g.t[k + 1] + _EPS:
            _, stamp, _, kind, value, noise = events[e]
            if kind == "attitude":
                filt.update_attitude(min(stamp, filt.time), value, noise)
            else:
                filt.update_position(min(stamp, filt.time), value, noise)
            e += 1
            nu += 1
        cpu_u += time.process_time() - c1
        out.append(filt.estimate())
    return FilterRun(
        t=np.array([x.t for x in out]), state=np.array([x.state for x in out]),
        covariance=np.array([x.covariance for x in out]),
        rotation=np.array([x.rotation for x in out]), bias=np.array([x.bias for x in out]),
        error_covariance=np.array([x.error_covariance for x in out]), dropped=filt.dropped,
        propagate_cpu=cpu_p / max(n - 1, 1), update_cpu=cpu_u / max(nu, 1),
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
