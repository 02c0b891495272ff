"""The plan: a sequence of segments (trivial rolls and steering iterations) evaluable at any time.

A segment is one trivial manoeuvre or one steering iteration; it is made of pieces (one circle, or
one geodesic roll) parametrised by *nominal* time, the time of the paper's constant-speed laws.
The timing law of remark 2 maps real time to nominal time within each segment: ``linear`` is the
identity; ``quintic`` is t(τ) = t_i + T (10s³ − 15s⁴ + 6s⁵), s = (τ − t_i)/T, which leaves the path
unchanged and makes the inputs and rotor speeds start and end every segment at zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import RobotParams

TIMING_LAWS = ("linear", "quintic")


class Piece(Protocol):
    """A smooth stretch of path on nominal time [0, duration]."""

    @property
    def kind(self) -> str: ...

    @property
    def duration(self) -> float: ...

    def state(self, t: ArrayLike) -> NDArray[np.float64]: ...

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]: ...

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]: ...


def piece_sample(
    piece: Piece, t: NDArray[np.float64], c: float
) -> tuple[NDArray, NDArray, NDArray]:
    """State, inputs and rotor speeds of ``piece`` at local times ``t``: its ``sample`` when it
    has one (a piece whose inputs follow from its state computes the state once), else its
    three methods."""
    sample = getattr(piece, "sample", None)
    if sample is not None:
        return sample(t, c)
    return piece.state(t), piece.inputs(t), piece.rotor_speeds(t, c)


def timing(law: str, s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Nominal progress and its rate for normalised real time ``s ∈ [0, 1]`` (remark 2)."""
    s = np.clip(s, 0.0, 1.0)
    if law == "linear":
        return s, np.ones_like(s)
    if law == "quintic":
        return s**3 * (10.0 - 15.0 * s + 6.0 * s * s), 30.0 * s * s * (1.0 - s) ** 2
    raise ValueError(f"timing must be one of {TIMING_LAWS}, got {law!r}")


@dataclass(frozen=True)
class Segment:
    """One trivial manoeuvre or one steering iteration.

    Attributes
    ----------
    part : str
        ``trivial_start``, ``heading``, ``position`` or ``trivial_end``.
    iteration : int
        Iteration index within the part (0 for trivial manoeuvres).
    t0 : float
        Start time in the plan [s].
    pieces : tuple
        The pieces in order; their nominal durations add up to the segment's duration.
    """

    part: str
    iteration: int
    t0: float
    pieces: tuple[Piece, ...] = field(repr=False)

    @property
    def duration(self) -> float:
        return float(sum(p.duration for p in self.pieces))

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    @property
    def final_state(self) -> tuple[float, ...]:
        """The state at the segment's end (its last piece's end)."""
        last = self.pieces[-1]
        return tuple(float(v) for v in last.state(last.duration))

    def _locate(self, nominal: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        ends = np.cumsum([p.duration for p in self.pieces])
        idx = np.minimum(np.searchsorted(ends, nominal, side="right"), len(self.pieces) - 1)
        starts = np.concatenate([[0.0], ends[:-1]])
        return idx, nominal - starts[idx]

    def evaluate(
        self, t: NDArray[np.float64], law: str, c: float
    ) -> tuple[NDArray, NDArray, NDArray, NDArray[np.intp]]:
        """States, inputs, rotor speeds and piece index at plan times ``t`` inside the segment."""
        T = self.duration
        nominal, rate = timing(law, (t - self.t0) / T)
        nominal = nominal * T
        idx, local = self._locate(nominal)
        n = t.shape[0]
        x, u, q = np.empty((n, 5)), np.empty((n, 2)), np.empty((n, 2))
        for j, piece in enumerate(self.pieces):
            m = idx == j
            if m.any():
                xs, us, qs = piece_sample(piece, local[m], c)
                x[m], u[m], q[m] = xs, us * rate[m, None], qs * rate[m, None]
        return x, u, q, idx


@dataclass(frozen=True)
class PlanSample:
    """Plan evaluated at times ``t``: state (N, 5), inputs u (N, 2), rotor speeds q̇ (N, 2), and
    for each sample the index of its segment and of the piece within the segment."""

    t: NDArray[np.float64]
    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    rotor_speeds: NDArray[np.float64]
    segment: NDArray[np.intp]
    piece: NDArray[np.intp]


@dataclass(frozen=True)
class Plan:
    """A state-to-state plan: segments in time order, evaluable at any time in [0, duration].

    ``start`` and ``final_state`` are in the order (ϑ, ϕ, ψ, x, y); ``final_state`` is where the
    original model goes under the plan's inputs (every piece is integrated exactly).
    """

    params: RobotParams
    start: tuple[float, ...]
    segments: tuple[Segment, ...] = field(repr=False)
    timing: str = "linear"

    @property
    def duration(self) -> float:
        return self.segments[-1].t1 if self.segments else 0.0

    @property
    def final_state(self) -> tuple[float, ...]:
        return self.segments[-1].final_state if self.segments else self.start

    def sample(self, t: ArrayLike, *, c: float | None = None) -> PlanSample:
        """Evaluate the plan at times ``t`` [s] (clipped to [0, duration]).

        Parameters
        ----------
        t : array_like
            Times; any shape, flattened.
        c : float, optional
            Rotor ratio (10) for the rotor speeds; defaults to the plan's parameters.
        """
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)).ravel(), 0.0, self.duration)
        c = self.params.c if c is None else float(c)
        n = tt.shape[0]
        x, u, q = np.tile(np.asarray(self.start), (n, 1)), np.zeros((n, 2)), np.zeros((n, 2))
        seg_idx = np.full(n, -1, dtype=np.intp)
        piece_idx = np.zeros(n, dtype=np.intp)
        if self.segments:
            ends = np.array([s.t1 for s in self.segments])
            seg_idx = np.minimum(np.searchsorted(ends, tt, side="right"), len(self.segments) - 1)
            for j, seg in enumerate(self.segments):
                m = seg_idx == j
                if m.any():
                    x[m], u[m], q[m], piece_idx[m] = seg.evaluate(tt[m], self.timing, c)
        return PlanSample(tt, x, u, q, seg_idx, piece_idx)

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """Predicted state(s) at time(s) t, shape (N, 5)."""
        return self.sample(t).state

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        """Inputs u = (ϑ̇, ϕ̇) at time(s) t, shape (N, 2)."""
        return self.sample(t).inputs

    def rotor_speeds(self, t: ArrayLike, c: float | None = None) -> NDArray[np.float64]:
        """Rotor pair speeds q̇1, q̇2 [rad/s] at time(s) t, shape (N, 2), for rotor ratio c."""
        return self.sample(t, c=c).rotor_speeds

    def boundaries(self) -> NDArray[np.float64]:
        """Segment start times and the end time."""
        return np.array([s.t0 for s in self.segments] + [self.duration])
