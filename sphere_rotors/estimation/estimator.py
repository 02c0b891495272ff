"""The estimator's interface for a controller: readings in, the estimate out.

A controller (the closed loop) holds an :class:`Estimator` and, at each of its steps, hands it
the sensor :class:`Reading` objects that arrived since the last step and the time it acts at:
``Estimator.update(readings, time) -> Estimate``. The gyro's readings step the filter; an
attitude or position reading carries the time it was *sampled* (its stamp, up to the
filter's history window in the past), and is re-propagated from there
(:class:`~sphere_rotors.estimation.eskf.ErrorStateFilter`). The estimate is the filter's,
predicted to ``time`` with the last gyro rate when the controller acts between gyro samples.

The noise of each reading is its sensor's spec in the :class:`SensorSuite` the estimator was
built with: the filter's model, not a figure the reading carries (a robot does not know its
sensor's error sample by sample).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.orientation import orientation_matrix
from ..planning.params import ParameterError, check_finite
from .eskf import ErrorStateFilter, Estimate, FilterOptions
from .sensors import SensorSuite

#: The kinds of reading, in the order ties at one time are applied: the gyro first (it moves
#: the filter's time), then the corrections.
KINDS = ("gyro", "attitude", "position")


@dataclass(frozen=True)
class Reading:
    """One sensor output as the robot receives it.

    Attributes
    ----------
    kind : str
        ``"gyro"``, ``"attitude"`` or ``"position"``.
    stamp : float
        Gyro: the end of the interval whose mean body rate ``value`` is; attitude and position:
        the time the sample was taken [s].
    value : ndarray
        Gyro: body rate (3,) [rad/s]; attitude: orientation (3, 3) ``[n1 | n2 | n3]``;
        position: the centre (x, y) [m].
    sensor : int
        Which of the suite's attitude sensors (0 for the others).
    """

    kind: str
    stamp: float
    value: NDArray[np.float64]
    sensor: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError(f"reading kind must be one of {KINDS}, got {self.kind!r}")
        object.__setattr__(self, "stamp", check_finite("stamp", self.stamp))
        object.__setattr__(self, "value", np.asarray(self.value, dtype=float))


class Estimator:
    """The state estimator a controller calls (module docstring).

    Parameters
    ----------
    suite : SensorSuite
        The robot's sensors (their specs are the filter's noise model).
    radius : float
        Shell radius [m] (the planner's ``RobotParams.R``).
    t0 : float
        Start time [s].
    state : array_like, shape (5,)
        The initial (ϑ, ϕ, ψ, x, y), e.g. the first attitude and position readings at rest.
    options : FilterOptions, optional
    rotation_std, position_std : float, optional
        Std of the initial orientation [rad] and centre [m]; by default the most accurate
        attitude sensor's and the position sensor's noise (``options.position_prior``
        without one).
    """

    def __init__(self, suite: SensorSuite, radius: float, *, t0: float, state: ArrayLike,
                 options: FilterOptions | None = None, rotation_std: float | None = None,
                 position_std: float | None = None) -> None:  # fmt: skip
        o = options if options is not None else FilterOptions()
        x = np.asarray(state, dtype=float)
        if x.shape != (5,) or not np.isfinite(x).all():
            raise ParameterError(f"state must be 5 finite numbers (ϑ, ϕ, ψ, x, y), got {state!r}")
        if rotation_std is None:
            rotation_std = min(a.noise for a in suite.attitude)
        if position_std is None:
            position_std = suite.position.noise if suite.position is not None else o.position_prior
        self.suite = suite
        self.filter = ErrorStateFilter(suite, radius, o, t0=t0,
                                       rotation=orientation_matrix(*x[:3]), position=x[3:],
                                       rotation_std=rotation_std, position_std=position_std)  # fmt: skip

    @property
    def time(self) -> float:
        """The filter's time: the end of the last gyro interval [s]."""
        return self.filter.time

    def update(self, readings: Iterable[Reading], time: float) -> Estimate:
        """Apply ``readings`` (in the order given; the gyro's with increasing stamps) and
        return the estimate at ``time`` (≥ the last gyro stamp).

        A correction stamped after the filter's time is an error (the gyro reading that
        covers it must come first); one older than the history window is dropped and counted
        in ``filter.dropped``.
        """
        f = self.filter
        for r in readings:
            if r.kind == "gyro":
                f.propagate(r.stamp, r.value)
            elif r.kind == "attitude":
                if not 0 <= r.sensor < len(self.suite.attitude):
                    raise ParameterError(f"attitude sensor {r.sensor} is not in the suite")
                f.update_attitude(r.stamp, r.value, self.suite.attitude[r.sensor].noise)
            else:
                if self.suite.position is None:
                    raise ParameterError("a position reading, but the suite has no position sensor")
                f.update_position(r.stamp, r.value, self.suite.position.noise)
        return f.predicted(time)
